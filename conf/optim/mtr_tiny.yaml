# MTR's schedule shape for the CPU-sized model, with a 50x higher lr: the paper's 1e-4 is for the paper's
# model over 150 epochs; at this size a CPU run of ~10 epochs needs a faster one to learn.
defaults:
  - mtr
  - _self_
optimizer:
  lr: 5.0e-3
scheduler:
  min_lr: 5.0e-5
