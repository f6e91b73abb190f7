# One GPU, bf16 autocast (the losses and metrics compute in float32/float64 regardless).
defaults:
  - cpu
  - _self_
accelerator: gpu
devices: 1
precision: bf16-mixed
max_epochs: 150
deterministic: false
log_every_n_steps: 50
