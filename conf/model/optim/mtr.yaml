# @package model
# MTR's optimisation (docs/method.md §2): AdamW lr 1e-4, weight decay 0.01; lr x0.5 at epochs 44, 48, 56, 58,
# floor 1e-6; gradient-norm clip 1000. Nested in the model config (model.optimizer.lr=...).
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true          # the module calls it with the parameters
  lr: 1.0e-4
  weight_decay: 0.01
scheduler:
  _target_: unitraj_awta.optim.step_decay
  _partial_: true          # the module calls it with the optimizer
  milestones: [44, 48, 56, 58]
  gamma: 0.5
  min_lr: 1.0e-6
scheduler_interval: epoch  # scheduler.step() once per epoch, as the official code
gradient_clip_val: 1000.0  # the trainer's (trainer.gradient_clip_val)
