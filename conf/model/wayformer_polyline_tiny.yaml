# wayformer_polyline at CPU size (~0.26 M parameters): the earlier default CPU model, kept for comparisons.
defaults:
  - optim: wayformer_tiny          # conf/model/optim/: optimizer, LR schedule, gradient clip
  - _self_
_target_: unitraj_awta.models.wayformer_polyline.WayformerPolyline
agent_feat_dim: ${data.agent_feat_dim}
map_feat_dim: ${data.map_feat_dim}
past_len: ${data.past_len}
future_len: ${data.future_len}
d_model: 64
num_heads: 4
ff_dim: 128
num_latents: 32
num_encoder_layers: 2
num_decoder_layers: 2
num_queries: 16
num_modes: 6
map_hidden: 32
map_layers: 2
head_hidden: 128
dropout: 0.0
activation: relu
query_init_scale: 0.1
