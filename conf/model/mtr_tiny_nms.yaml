# Vanilla MTR at the CPU size of mtr_tiny (the paper's Table IV baseline): 64 queries, one per intention
# point, NMS to 6 modes at 2.5 m at inference. Pair it with `loss=wta loss.assign=anchor`.
defaults:
  - mtr_tiny
  - _self_
# required: `python -m data_prep intention-points --cache DIR --k 64 --output FILE`
intention_points: null
num_queries: 64
nms: true
