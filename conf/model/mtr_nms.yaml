# Vanilla MTR (WTA + NMS baseline, docs/method.md §3): mtr.yaml with 64 queries, one per intention point,
# NMS to 6 modes at 2.5 m at inference; trains exactly as MTR.
defaults:
  - mtr
  - _self_
# null: train.py computes 64 k-means points per object type from the training cache once (stored beside
# it as <train_dir>.intention_points_k64_seed0.npz, reused later); or a file from
# `python -m data_prep intention-points --cache DIR --k 64 --output FILE`, which then wins
intention_points: null
num_queries: 64
nms: true
renormalize: true         # false: raw 64-way probabilities of the kept modes (the paper)
