# av2 caches built with python -m data_prep av2 (UniTraj window: current frame 20 of the raw frames).
defaults:
  - cache
  - _self_
name: av2
