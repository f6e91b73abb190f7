# @package _global_
# MTR on the Waymo Open Motion Dataset, as the paper's code (docs/method.md §2, §8): 64 agents x 768 polylines x 20 points per sample,
# 8 GPUs x 32 = 256 per step, 150 epochs, seed 42, top-5 checkpoints by val minFDE6.
# Optimizer / LR schedule: conf/model/optim/mtr.yaml, nested in the model config (AdamW 1e-4, x0.5 at 44/48/56/58, clip 1000).
# The loss comes from the experiment that includes this file.
defaults:
  - override /data: womd
  - override /data/sample: mtr   # conf/data/sample/mtr.yaml
  - override /model: mtr
  - override /trainer: ddp

seed: 42
data:
  batch_size: 32          # per GPU (256 in total on 8 GPUs)
  val_batch_size: 64
trainer:
  devices: 8
  max_epochs: 150
callbacks:
  best_checkpoint:
    save_top_k: 5
