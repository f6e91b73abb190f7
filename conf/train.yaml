# python train.py [data=...] [model=...] [loss=...] [trainer=...] [logger=...] [experiment=...] key=value ...
# Every group has one file per option under conf/<group>/. The optimizer/schedule follows the model
# (conf/optim/<model>.yaml); `optim=...` overrides it.
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - model: wayformer_tiny
  - optim: ${model}
  - loss: awta_auto
  - trainer: cpu
  - logger: wandb
  - experiment: null

seed: 0
# resume: a checkpoint to continue from (optimizer, scheduler, epoch and step are restored; the loss
# schedules are functions of epoch/step, so the run continues exactly as an uninterrupted one)
ckpt_path: null
# this run's folder (checkpoints/, metrics.json, history.csv, logger files); Hydra's per-run/per-job dir
run_dir: ${hydra:runtime.output_dir}
# the logger's run name: the job's overrides (e.g. "loss.T0=5,loss=awta"), or "train" without any
run_name: ${run_name_of:${hydra:job.override_dirname},${hydra:job.name}}

module:
  num_modes: 6            # hypotheses kept for metrics / plots / submissions (model.select_modes)
  miss_threshold: 2.0
  breakdowns: false       # per object / trajectory type / Kalman bucket at every validation (evaluate.py always)

callbacks:
  best_checkpoint:        # top-k by val minFDE6 (flat names: a "/" from the metric's name would make folders)
    _target_: unitraj_awta.checkpoints.CheckedCheckpoint   # ModelCheckpoint + a .sha256 beside each file
    dirpath: ${run_dir}/checkpoints
    monitor: val/minFDE6
    mode: min
    save_top_k: 1
    save_last: false
    filename: "best-epoch{epoch:03d}-minFDE6_{val/minFDE6:.4f}"
    auto_insert_metric_name: false
  last_checkpoint:        # checkpoints/last.ckpt after every epoch, whatever the metric did (for resume)
    _target_: unitraj_awta.checkpoints.CheckedCheckpoint
    dirpath: ${run_dir}/checkpoints
    filename: last
    monitor: null
    save_top_k: 1
    enable_version_counter: false
  nonfinite_guard:        # stop at a NaN / inf loss or gradient, naming the step and the batch's samples
    _target_: unitraj_awta.guards.NonFiniteGuard
  metrics_file:
    _target_: unitraj_awta.module.MetricsFileWriter
    run_dir: ${run_dir}
  plots:
    _target_: unitraj_awta.viz.ValidationPlots
    num_plots: 4
    every_n_epochs: 5
    out_dir: ${run_dir}/plots

hydra:
  job:
    chdir: false          # relative paths stay relative to the launch directory
    config:
      override_dirname:
        kv_sep: "="
        item_sep: ","
        exclude_keys: [run_dir, run_name, ckpt_path, paths.data_dir, paths.output_dir, data.train_dir,
                       data.val_dir, data.test_dir, trainer.devices, trainer.num_nodes, data.num_workers,
                       hydra/launcher]
  run:
    dir: ${paths.output_dir}/runs/${now:%Y-%m-%d_%H-%M-%S-%f}
  sweep:
    dir: ${paths.output_dir}/multirun/${now:%Y-%m-%d_%H-%M-%S-%f}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
