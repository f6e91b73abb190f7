# checkpoints/last.ckpt after every epoch, whatever the metric did (for resume)
last_checkpoint:
  _target_: unitraj_awta.checkpoints.CheckedCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
