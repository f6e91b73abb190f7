# @package _global_
# MTR + Relaxed WTA on AV2 (paper baseline, reimplemented: docs/method.md §1).
defaults:
  - base/mtr_av2
  - override /loss: rwta

loss:
  eps: 0.05           # 0.95 on the winner, 0.01 on each other hypothesis at K = 6
  assign: ade
  cls_reduction: sum    # CE summed over the device batch, as MTR/UniTraj (docs/method.md §2, §6.9)
