# @package _global_
# Vanilla MTR on WOMD (docs/method.md §3): 64 intention-point queries, WTA on the anchor nearest the GT endpoint
# (not on predictions), NMS (2.5 m) from 64 to 6 modes at inference.
defaults:
  - base/mtr_womd
  - override /model: mtr_nms
  - override /loss: wta

# 64 intention points per object type: computed from the training cache by train.py on the first run
# (stored beside it); model.intention_points=FILE (python -m data_prep intention-points) overrides them
model:
  renormalize: true     # NMS scores over the kept 6 sum to 1; false = the paper's raw scores (its Brier)

loss:
  assign: anchor
  cls_reduction: sum    # CE summed over the device batch, as MTR/UniTraj (docs/method.md §2, §6.9)
