# @package _global_
# MTR + annealed WTA on AV2 (paper): q = softmax(-ADE / T), T = T0 * rho^epoch, T0 / rho from
# MTR AV2: 10 / 0.834.
defaults:
  - base/mtr_av2
  - override /loss: awta

loss:
  T0: 10.0
  rho: 0.834
  schedule: exp
  schedule_unit: epoch
  assign: ade
  cls_reduction: sum    # CE summed over the device batch, as MTR/UniTraj (docs/method.md §2, §6.9)
