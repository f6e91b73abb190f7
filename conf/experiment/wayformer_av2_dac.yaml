# @package _global_
# Wayformer + Divide-and-conquer WTA on AV2 (paper baseline, reimplemented: docs/method.md §1).
defaults:
  - base/wayformer_av2
  - override /loss: dac

loss:
  stage_epochs: null  # 150 epochs split evenly into the depths 0, 1, 2, 3
  assign: ade
  cls_reduction: mean
