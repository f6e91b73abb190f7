# python -m data_prep <source> [--preset P] [--current-frame N] [--set key=value ...]: the sample config of the
# cache it writes, composed from the same files as training's: data=<source> (its window, conf/data/),
# data/sample=<preset> (conf/data/sample/), then data.sample.<key>=<value> per --set (Hydra override syntax).
# Only data.sample is read (data_prep/presets.py).
defaults:
  - data: synthetic
  - _self_
