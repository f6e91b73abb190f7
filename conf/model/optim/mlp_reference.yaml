# @package model
# Adam at 1e-3, cosine-annealed over the run (one scheduler step per epoch), gradient-norm clip 5.
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true          # the module calls it with the parameters
  lr: 1.0e-3
  weight_decay: 0.0
scheduler:
  _target_: torch.optim.lr_scheduler.CosineAnnealingLR
  _partial_: true          # the module calls it with the optimizer
  T_max: ${trainer.max_epochs}
scheduler_interval: epoch
gradient_clip_val: 5.0     # the trainer's (trainer.gradient_clip_val)
