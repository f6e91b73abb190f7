# Vanilla MTR at the CPU size of mtr_tiny (the paper's Table IV baseline): 64 queries, one per intention
# point, NMS to 6 modes at 2.5 m at inference. Pair it with `loss=wta loss.assign=anchor`.
defaults:
  - mtr_tiny
  - _self_
intention_points: null    # as mtr_nms.yaml: k-means points of the training cache, or a file
num_queries: 64
nms: true
