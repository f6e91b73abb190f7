# The callbacks of every run, one file each in conf/callbacks/ (as lightning-hydra-template):
# `callbacks.plots=null` drops one, `callbacks.best_checkpoint.save_top_k=5` sets one.
defaults:
  - best_checkpoint
  - last_checkpoint
  - nonfinite_guard
  - metrics_file
  - plots
  - _self_
