# One CPU process, deterministic: `python train.py` finishes in minutes on a laptop.
_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
num_nodes: 1
strategy: auto
precision: 32-true
max_epochs: 15             # the default run: 2,400 steps of 32, ~4.5 min on 2 cores (README)
max_steps: -1
deterministic: true
benchmark: false
gradient_clip_val: ${model.gradient_clip_val}   # the model's (conf/model/optim/)
gradient_clip_algorithm: norm
check_val_every_n_epoch: 1
log_every_n_steps: 10
num_sanity_val_steps: 2
limit_train_batches: null
limit_val_batches: null
accumulate_grad_batches: 1
enable_progress_bar: true
enable_model_summary: true
use_distributed_sampler: true
