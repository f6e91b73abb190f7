# python train.py [data=...] [model=...] [loss=...] [trainer=...] [logger=...] [experiment=...] key=value ...
# Every group has one file per option under conf/<group>/. The sample sizes are a preset the data config
# picks (conf/data/sample/, `data/sample=mtr`); the optimizer / LR schedule is nested in the model config
# (conf/model/optim/, `model.optimizer.lr=...`, `model/optim=mtr`).
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - model: wayformer_tiny
  - loss: awta_auto
  - callbacks: default
  - trainer: cpu
  - logger: wandb
  - experiment: null

seed: 0
# flush subnormal floats (< 1.2e-38) to zero on the CPU: aWTA's cold softmax gives the losing hypotheses
# weights ~1e-40, and arithmetic on such numbers is ~20x slower on x86; a trained Wayformer-tiny step took
# 1.56 CPU-s instead of 0.19 at T = 0.03 m (docs/performance.md). Values change by less than 1.2e-38.
flush_denormal: true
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
