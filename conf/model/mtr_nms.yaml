# Vanilla MTR (WTA + NMS baseline, docs/method.md §3): 64 queries, one per intention point, NMS to 6 at 2.5 m.
_target_: unitraj_awta.models.mtr.MTR
agent_feat_dim: ${data.agent_feat_dim}
map_feat_dim: ${data.map_feat_dim}
past_len: ${data.past_len}
future_len: ${data.future_len}
# null: train.py computes 64 k-means points per object type from the training cache once (stored beside
# it as <train_dir>.intention_points_k64_seed0.npz, reused later); or a file from
# `python -m data_prep intention-points --cache DIR --k 64 --output FILE`, which then wins
intention_points: null
num_queries: 64
d_encoder: 256
encoder_layers: 6
encoder_heads: 8
encoder_knn: 7             # neighbours of each token in the local attention, self included (MF_aWTA: 7; MTR: 16)
agent_hidden: 256
agent_layers: 3
agent_pre_layers: 1
map_hidden: 64
map_layers: 5
map_pre_layers: 3
d_decoder: 512
d_map_decoder: 256
decoder_layers: 6
decoder_heads: 8
num_base_polylines: 256
num_waypoint_polylines: 128
map_center_offset: [30.0, 0.0]
dropout: 0.1
nms: true
nms_threshold: 2.5
renormalize: true         # false: raw 64-way probabilities of the kept modes (the paper)
traj_scale: 1.0           # metres per unit of the regression heads' output (1 = the paper)
query_init: zeros         # zeros (MTR) | random (learned initial query content)
polyline_norm: batch      # PointNet per-point norm: batch (MTR) | layer
mlp_norm: batch           # decoder MLPs' norm: batch (MTR; amplifies what differs between queries) | layer
