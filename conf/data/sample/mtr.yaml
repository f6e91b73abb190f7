# UniTraj's MTR sample (docs/method.md §8): 64 agents x 768 polylines x 20 points; the map split into pieces
# at gaps, the 768 nearest at any range. The MTR experiments pick it.
defaults:
  - wayformer
  - _self_
max_agents: 64
max_polylines: 768
max_points: 20
map_selection: split
