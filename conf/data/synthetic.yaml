# Synthetic multimodal intersections (data_prep/synthetic.py); created on first use if missing.
defaults:
  - cache
  - override sample: synthetic
  - _self_
name: synthetic
# the folder names the split and the sample sizes, so different settings never share a cache
split_name: synthetic_s${data.synthetic.seed}_n${data.synthetic.train_scenes}_${data.synthetic.val_scenes}_a${data.sample.max_agents}_m${data.sample.max_polylines}_p${data.sample.max_points}x${data.sample.point_spacing}_${data.sample.map_selection}
train_dir: ${paths.data_dir}/${data.split_name}/train
val_dir: ${paths.data_dir}/${data.split_name}/val
synthetic:
  train_scenes: 1500
  val_scenes: 150
  seed: 0
sample:
  current_frame: null        # synthetic scenes have their current frame at index 20
