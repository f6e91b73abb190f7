# The paper's Wayformer architecture (model=wayformer, same layers, init and heads) at CPU size, for tests,
# smoke runs and the default `python train.py`: d 64, 32 latents, 2 decoder layers, 16 queries (6 decoded).
defaults:
  - optim: wayformer_tiny          # conf/model/optim/: optimizer, LR schedule, gradient clip
  - _self_
_target_: unitraj_awta.models.wayformer.Wayformer
agent_feat_dim: ${data.agent_feat_dim}
map_feat_dim: ${data.map_feat_dim}
past_len: ${data.past_len}
future_len: ${data.future_len}
max_agents: ${oc.select:data.sample.max_agents,32}
d_model: 64
num_heads: 4
widening: 2
num_latents: 32
num_encoder_layers: 2
num_decoder_layers: 2
num_queries: 16
num_modes: 6
dropout: 0.0
query_init_scale: 0.1
position_scale: 10.0      # metres per model unit (inputs / 10, output positions x 10; the paper's 1.0 learns too slowly
                          # for a CPU run: docs/method.md §7.10)
