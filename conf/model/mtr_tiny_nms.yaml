# Vanilla MTR at the CPU size of mtr_tiny (the paper's Table IV baseline): 64 queries, one per intention
# point, NMS to 6 modes at 2.5 m at inference. Pair it with `loss=wta loss.assign=anchor`.
defaults:
  - mtr_tiny
  - _self_
# null: train.py computes 64 k-means points per object type from the training cache once (stored beside
# it as <train_dir>.intention_points_k64_seed0.npz, reused later); or a file from
# `python -m data_prep intention-points --cache DIR --k 64 --output FILE`, which then wins
intention_points: null
num_queries: 64
nms: true
