# MTR_wo_anchor (the aWTA setting): 6 queries from k-means intention points, NMS off. ~64 M parameters.
defaults:
  - optim: mtr          # conf/model/optim/: optimizer, LR schedule, gradient clip
  - _self_
_target_: unitraj_awta.models.mtr.MTR
agent_feat_dim: ${data.agent_feat_dim}
map_feat_dim: ${data.map_feat_dim}
past_len: ${data.past_len}
future_len: ${data.future_len}
# docs/method.md §2: KMeans(6, random_state=42, n_init="auto") over MTR's 64 VEHICLE intention points, frozen.
# Or a path to an npz from `python -m data_prep intention-points` (64 per type are reduced to 6).
intention_points: [[139.33, 0.24], [33.74, -17.87], [39.37, 28.96], [10.73, 10.22], [81.27, 1.06], [194.08, 1.16]]
num_queries: 6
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
nms: false
nms_threshold: 2.5
renormalize: true
traj_scale: 1.0           # metres per unit of the regression heads' output (1 = the paper)
query_init: zeros         # zeros (MTR) | random (learned initial query content)
polyline_norm: batch      # PointNet per-point norm: batch (MTR) | layer
mlp_norm: batch           # decoder MLPs' norm: batch (MTR; amplifies what differs between queries) | layer
detach_query_center: false  # true: a layer's endpoint gets no gradient from the next layer's query centre (method.md §7.10)
