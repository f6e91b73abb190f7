# womd caches built with python -m data_prep womd (UniTraj window: current frame 20 of the raw frames).
_target_: unitraj_awta.data.datamodule.ForecastDataModule
name: womd
train_dir: ${paths.data_dir}/womd/train   # python -m data_prep womd --input ... --output <this>
val_dir: ${paths.data_dir}/womd/val
test_dir: null
synthetic: null
sample:
  past_len: 21
  future_len: 60
  current_frame: 20         # UniTraj's window (paper numbers); null = the dataset's official frame
  max_agents: 32
  max_polylines: 384
  max_points: 30
  point_spacing: 0.5
  map_range: 100.0
  center_offset: [30.0, 0.0]
  object_types: [VEHICLE]
  agent_filter: unitraj     # scenes without a to-predict list: UniTraj's whole-scene rule; window = ours
  min_valid_ratio: 0.5
  min_vehicle_motion: 2.0
  map_selection: box        # UniTraj's Wayformer map; split = its MTR map (the mtr experiments); resample = ours
  break_distance: 1.0       # split: a longer gap between consecutive points starts a new polyline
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
