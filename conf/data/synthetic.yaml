# Synthetic multimodal intersections (data_prep/synthetic.py); created on first use if missing.
_target_: unitraj_awta.data.datamodule.ForecastDataModule
name: synthetic
# the folder names the split and the sample sizes, so different settings never share a cache
split_name: synthetic_s${data.synthetic.seed}_n${data.synthetic.train_scenes}_${data.synthetic.val_scenes}_a${data.sample.max_agents}_m${data.sample.max_polylines}_p${data.sample.max_points}_${data.sample.map_selection}
train_dir: ${paths.data_dir}/${data.split_name}/train
val_dir: ${paths.data_dir}/${data.split_name}/val
test_dir: null
synthetic:
  train_scenes: 1500
  val_scenes: 150
  seed: 0
sample:
  past_len: 21
  future_len: 60
  current_frame: null        # synthetic scenes have their current frame at index 20
  max_agents: 32
  max_polylines: 64
  max_points: 30
  point_spacing: 0.5
  map_range: 100.0
  center_offset: [30.0, 0.0]
  object_types: [VEHICLE]
  agent_filter: unitraj     # unused here: every synthetic scene lists its agents to predict
  min_valid_ratio: 0.5
  min_vehicle_motion: 2.0
  map_selection: resample   # ours (the study's numbers were made with it); box / split = UniTraj's
  break_distance: 1.0
features:
  mask_z: true
  mask_size: true
batch_size: 32
val_batch_size: 64
num_workers: 0
pin_memory: false
persistent_workers: false
shuffle: true
# read by the model configs; must agree with `sample` (checked by the datamodule)
past_len: ${data.sample.past_len}
future_len: ${data.sample.future_len}
agent_feat_dim: 39   # 18 + past_len
map_feat_dim: 29
