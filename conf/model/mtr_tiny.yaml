# MTR for CPU tests and smoke runs (~0.8 M parameters); same architecture as mtr.yaml
# (6 queries, 6 decoder layers).
defaults:
  - optim: mtr_tiny          # conf/model/optim/: optimizer, LR schedule, gradient clip
  - _self_
_target_: unitraj_awta.models.mtr.MTR
agent_feat_dim: ${data.agent_feat_dim}
map_feat_dim: ${data.map_feat_dim}
past_len: ${data.past_len}
future_len: ${data.future_len}
intention_points: [[139.33, 0.24], [33.74, -17.87], [39.37, 28.96], [10.73, 10.22], [81.27, 1.06], [194.08, 1.16]]
num_queries: 6
d_encoder: 48
encoder_layers: 2
encoder_heads: 4
encoder_knn: 8
agent_hidden: 48
agent_layers: 2
agent_pre_layers: 1
map_hidden: 64            # the map PointNet of mtr.yaml (64 wide, 5 layers, 3 before the pool): at 32 / 3 / 1 the
map_layers: 5             # study's WTA run plateaued at 5.3-6.3 m from epoch 11 (docs/method.md §7.10)
map_pre_layers: 3
d_decoder: 48
d_map_decoder: 32
decoder_layers: 6
decoder_heads: 4
num_base_polylines: 64
num_waypoint_polylines: 32
map_center_offset: [30.0, 0.0]
dropout: 0.0
nms: false
nms_threshold: 2.5
renormalize: true
traj_scale: 10.0          # metres per unit of the heads' output: a 10-epoch CPU run cannot grow O(1) outputs to ~100 m
query_init: zeros         # zeros (MTR) | random (learned initial query content)
polyline_norm: batch      # PointNet per-point norm: batch (MTR) | layer
mlp_norm: batch           # decoder MLPs' norm: batch (MTR; amplifies what differs between queries) | layer
detach_query_center: false  # true: a layer's endpoint gets no gradient from the next layer's query centre (method.md §7.10)
