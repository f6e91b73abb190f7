# @package _global_
# MTR + plain Winner-Takes-All on WOMD (paper baseline): q = 1 on argmin_k ADE_k.
defaults:
  - base/mtr_womd
  - override /loss: wta

loss:
  assign: ade
  cls_reduction: sum    # CE summed over the device batch, as MTR/UniTraj (docs/method.md §2, §6.9)
