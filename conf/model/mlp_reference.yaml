# A plain 3-layer MLP on the ego history + every point (2.5 m apart in the synthetic sample) of the first
# 64 polylines (issue 13): the reference row any scene encoder should beat. Train it with loss=wta loss.regression=l2.
defaults:
  - optim: mlp_reference          # conf/model/optim/: optimizer, LR schedule, gradient clip
  - _self_
_target_: unitraj_awta.models.mlp_reference.MLPReference
agent_feat_dim: ${data.agent_feat_dim}
past_len: ${data.past_len}
future_len: ${data.future_len}
num_modes: 6
hidden: 512
num_polylines: 64
num_points: ${data.sample.max_points}
point_stride: 1       # the synthetic sample's points are 2.5 m apart (conf/data/sample/synthetic.yaml)
position_scale: 10.0   # metres per output unit
