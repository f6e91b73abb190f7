# @package _global_
# MTR + Evolving WTA on AV2 (paper baseline, reimplemented: docs/method.md §1).
defaults:
  - base/mtr_av2
  - override /loss: ewta

loss:
  stage_epochs: null  # 150 epochs split evenly into the stages n = 6, 3, 1
  assign: ade
  cls_reduction: sum    # CE summed over the device batch, as MTR/UniTraj (docs/method.md §2, §6.9)
