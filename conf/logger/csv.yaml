# Plain CSV: <run dir>/csv/metrics.csv
_target_: lightning.pytorch.loggers.CSVLogger
save_dir: ${run_dir}
name: csv
version: ""
