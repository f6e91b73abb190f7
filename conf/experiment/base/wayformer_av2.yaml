# @package _global_
# Wayformer on Argoverse 2, as the paper's code (docs/method.md §2, §8): 32 agents x 384 polylines x 30 points per sample,
# 8 GPUs x 16 = 128 per step, 150 epochs, seed 42, top-5 checkpoints by val minFDE6.
# Optimizer / LR schedule: conf/optim/wayformer.yaml (AdamW eps 1e-4, OneCycle 2e-4, clip 5).
# The loss comes from the experiment that includes this file.
defaults:
  - override /data: av2
  - override /model: wayformer
  - override /trainer: ddp

seed: 42
data:
  batch_size: 16          # per GPU (128 in total on 8 GPUs)
  val_batch_size: 64
  sample:
    max_agents: 32
    max_polylines: 384
    max_points: 30
  agent_feat_dim: 39      # 18 + past_len (21)
  map_feat_dim: 29
trainer:
  devices: 8
  max_epochs: 150
callbacks:
  best_checkpoint:
    save_top_k: 5
