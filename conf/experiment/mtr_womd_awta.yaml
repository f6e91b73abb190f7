# @package _global_
# MTR + annealed WTA on WOMD (paper): q = softmax(-ADE / T), T = T0 * rho^epoch, T0 / rho from
# MTR WOMD: 10 / 0.834.
defaults:
  - base/mtr_womd
  - override /loss: awta

loss:
  T0: 10.0
  rho: 0.834
  schedule: exp
  schedule_unit: epoch
  assign: ade
  cls_reduction: sum    # CE summed over the device batch, as MTR/UniTraj (docs/method.md §2, §6.9)
