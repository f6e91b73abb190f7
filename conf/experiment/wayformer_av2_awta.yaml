# @package _global_
# Wayformer + annealed WTA on AV2 (paper): q = softmax(-ADE / T), T = T0 * rho^epoch, T0 / rho from
# the released Wayformer AV2 config: 12 / 0.89 (the paper text says 8 / 0.89).
defaults:
  - base/wayformer_av2
  - override /loss: awta

loss:
  T0: 12.0
  rho: 0.89
  schedule: exp
  schedule_unit: epoch
  assign: ade
  cls_reduction: mean
