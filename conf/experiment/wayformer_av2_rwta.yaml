# @package _global_
# Wayformer + Relaxed WTA on AV2 (paper baseline, reimplemented: docs/method.md §1).
defaults:
  - base/wayformer_av2
  - override /loss: rwta

loss:
  eps: 0.05           # 0.95 on the winner, 0.01 on each other hypothesis at K = 6
  assign: ade
  cls_reduction: mean
