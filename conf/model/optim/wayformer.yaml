# @package model
# Wayformer's optimisation (docs/method.md §2): AdamW eps 1e-4 (torch's default weight decay 0.01) with OneCycleLR,
# max_lr 2e-4 over max_epochs epoch-steps, pct_start 0.02, div 100, final_div 10; gradient-norm clip 5.
# Nested in the model config (model.optimizer.lr=...); `model/optim=mtr` swaps the whole block.
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true          # the module calls it with the parameters
  lr: 2.0e-4               # OneCycleLR sets the lr itself (max_lr / div_factor at the start)
  eps: 1.0e-4
  weight_decay: 0.01
scheduler:
  _target_: torch.optim.lr_scheduler.OneCycleLR
  _partial_: true          # the module calls it with the optimizer
  max_lr: 2.0e-4
  total_steps: ${trainer.max_epochs}   # one scheduler step per epoch
  pct_start: 0.02
  div_factor: 100
  final_div_factor: 10
scheduler_interval: epoch  # scheduler.step() once per epoch (Lightning's interval: epoch | step)
gradient_clip_val: 5.0     # the trainer's (trainer.gradient_clip_val)
