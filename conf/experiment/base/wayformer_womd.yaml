# @package _global_
# Wayformer on the Waymo Open Motion Dataset, as the paper's code (docs/method.md §2, §8): 32 agents x 384 polylines x 30 points per sample,
# 8 GPUs x 16 = 128 per step, 150 epochs, seed 42, top-5 checkpoints by val minFDE6.
# Optimizer / LR schedule: conf/model/optim/wayformer.yaml, nested in the model config (AdamW eps 1e-4, OneCycle 2e-4, clip 5).
# The loss comes from the experiment that includes this file.
defaults:
  - override /data: womd
  - override /data/sample: wayformer   # conf/data/sample/wayformer.yaml
  - override /model: wayformer
  - override /trainer: ddp

seed: 42
data:
  batch_size: 16          # per GPU (128 in total on 8 GPUs)
  val_batch_size: 64
trainer:
  devices: 8
  max_epochs: 150
callbacks:
  best_checkpoint:
    save_top_k: 5
