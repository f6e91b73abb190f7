# This project's earlier Wayformer with polyline map tokens (PointNet), at paper width: NOT the paper's
# network (that is model=wayformer); its differences: unitraj_awta/models/wayformer_polyline.py. 15.15 M parameters.
defaults:
  - optim: wayformer          # conf/model/optim/: optimizer, LR schedule, gradient clip
  - _self_
_target_: unitraj_awta.models.wayformer_polyline.WayformerPolyline
agent_feat_dim: ${data.agent_feat_dim}
map_feat_dim: ${data.map_feat_dim}
past_len: ${data.past_len}
future_len: ${data.future_len}
d_model: 256
num_heads: 4
ff_dim: 1024
num_latents: 192
num_encoder_layers: 7      # latent self-attention layers after the cross-attention
num_decoder_layers: 8
num_queries: 64
num_modes: 6               # the first num_modes queries are decoded
map_hidden: 64             # PointNet per-point width of the polyline encoder
map_layers: 3
head_hidden: 512
dropout: 0.1               # residual branches only
activation: relu
query_init_scale: 0.1
