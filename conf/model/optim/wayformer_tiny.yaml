# @package model
# Wayformer's schedule shape for the CPU-sized models, with a 25x higher peak: the paper's 2e-4 is for the
# paper's model over 150 epochs; at this size a CPU run of 15 epochs needs a faster one to learn
# (the study's 30 epochs of 426 steps want 1e-3: studies/wta.py).
defaults:
  - wayformer
  - _self_
scheduler:
  max_lr: 5.0e-3
