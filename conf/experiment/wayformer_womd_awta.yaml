# @package _global_
# Wayformer + annealed WTA on WOMD (paper): q = softmax(-ADE / T), T = T0 * rho^epoch, T0 / rho from
# the released Wayformer WOMD config: 8 / 0.834 (the paper text says 8 / 0.89).
defaults:
  - base/wayformer_womd
  - override /loss: awta

loss:
  T0: 8.0
  rho: 0.834
  schedule: exp
  schedule_unit: epoch
  assign: ade
  cls_reduction: mean
