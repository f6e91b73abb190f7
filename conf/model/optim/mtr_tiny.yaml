# @package model
# MTR's schedule shape for the CPU-sized model, with a 50x higher lr: the paper's 1e-4 is for the paper's
# model over 150 epochs; at this size a CPU run of ~10 epochs needs a faster one to learn. The halvings
# come at 40-90 % of a 10-epoch run (MTR's 44/48/56/58 would never be reached).
defaults:
  - mtr
  - _self_
optimizer:
  lr: 5.0e-3
scheduler:
  milestones: [4, 6, 8, 9]
  min_lr: 5.0e-5
