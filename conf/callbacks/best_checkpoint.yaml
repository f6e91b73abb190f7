# top-k by val minFDE6 (flat names: a "/" from the metric's name would make folders)
best_checkpoint:
  _target_: unitraj_awta.checkpoints.CheckedCheckpoint   # ModelCheckpoint + a .sha256 beside each file
  dirpath: ${run_dir}/checkpoints
  monitor: val/minFDE6
  mode: min
  save_top_k: 1
  save_last: false
  filename: "best-epoch{epoch:03d}-minFDE6_{val/minFDE6:.4f}"
  auto_insert_metric_name: false
