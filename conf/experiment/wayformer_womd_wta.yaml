# @package _global_
# Wayformer + plain Winner-Takes-All on WOMD (paper baseline): q = 1 on argmin_k ADE_k.
defaults:
  - base/wayformer_womd
  - override /loss: wta

loss:
  assign: ade
  cls_reduction: mean
