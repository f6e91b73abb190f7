# @package _global_
# MTR + Divide-and-conquer WTA on AV2 (paper baseline, reimplemented: docs/method.md §1).
defaults:
  - base/mtr_av2
  - override /loss: dac

loss:
  stage_epochs: null  # 150 epochs split evenly into the depths 0, 1, 2, 3
  assign: ade
  cls_reduction: sum    # CE summed over the device batch, as MTR/UniTraj (docs/method.md §2, §6.9)
