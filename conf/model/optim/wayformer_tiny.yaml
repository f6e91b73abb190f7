# @package model
# Wayformer's schedule shape for the CPU-sized models, with a 25x higher peak: the paper's 2e-4 is for the
# paper's model over 150 epochs; at this size a CPU run of ~10 epochs needs a faster one to learn.
defaults:
  - wayformer
  - _self_
scheduler:
  max_lr: 5.0e-3
