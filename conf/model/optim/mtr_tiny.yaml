# @package model
# MTR's schedule shape for the CPU-sized model, with a 50x higher lr: the paper's 1e-4 is for the paper's
# model over 150 epochs; at this size a CPU run of 10-30 epochs needs a faster one to learn. The halvings
# come at 40, 60, 80 and 90 % of the run, whatever its length ([6, 9, 12, 14] for the CPU trainer's
# 15 epochs; MTR's 44/48/56/58 would never be reached).
defaults:
  - mtr
  - _self_
optimizer:
  lr: 5.0e-3
scheduler:
  milestones: ${epochs_at:${trainer.max_epochs},[0.4,0.6,0.8,0.9]}
  min_lr: 5.0e-5
