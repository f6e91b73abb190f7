# The paper's Wayformer, layer for layer as UniTraj / MF_aWTA (method/wayformer.yaml): per-point map tokens,
# d 256, 4 heads, feed-forward 4 d (GELU), 192 latents, 1 cross- + 2 self-attention encoder layers,
# 8 decoder layers, 64 queries of which the first 6 are decoded, attention dropout 0.1.
# 15,184,685 parameters at 39 / 29 features, 21 past / 60 future frames and 32 agents.
defaults:
  - optim: wayformer          # conf/model/optim/: optimizer, LR schedule, gradient clip
  - _self_
_target_: unitraj_awta.models.wayformer.Wayformer
agent_feat_dim: ${data.agent_feat_dim}
map_feat_dim: ${data.map_feat_dim}
past_len: ${data.past_len}
future_len: ${data.future_len}
max_agents: ${oc.select:data.sample.max_agents,32}   # agent embedding rows: max_agents + 1
d_model: 256
num_heads: 4
widening: 4                # feed-forward hidden width = widening * d_model
num_latents: 192           # UniTraj's num_queries_enc
num_encoder_layers: 2      # latent self-attention layers after the cross-attention
num_decoder_layers: 8
num_queries: 64            # UniTraj's num_queries_dec
num_modes: 6               # the first num_modes queries are decoded
dropout: 0.1               # on the attention weights (the official Perceiver's)
query_init_scale: 0.1
position_scale: 1.0       # metres per model unit: raw metres in and out, as the paper (models/units.py)
