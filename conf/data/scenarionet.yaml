# scenarionet caches built with python -m data_prep scenarionet (UniTraj window: current frame 20 of the raw frames).
defaults:
  - cache
  - _self_
name: scenarionet
