# <run dir>/metrics.json (last validation) and history.csv (one row per epoch)
metrics_file:
  _target_: unitraj_awta.module.MetricsFileWriter
  run_dir: ${run_dir}
