# <run dir>/metrics.json (last validation; history.csv, one row per epoch, is train.py's HistoryLogger)
metrics_file:
  _target_: unitraj_awta.module.MetricsFileWriter
  run_dir: ${run_dir}
