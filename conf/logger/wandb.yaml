# Weights & Biases, one run per Hydra job, named from its overrides. Offline unless WANDB_MODE says
# otherwise (train.py defaults WANDB_MODE=offline; `wandb sync <run dir>/wandb/offline-run-*` uploads later).
_target_: lightning.pytorch.loggers.WandbLogger
project: unitraj-awta
name: ${run_name}
save_dir: ${run_dir}
group: null
tags: []
job_type: train
log_model: false
