# wayformer_polyline trains exactly as the paper's Wayformer
defaults:
  - wayformer
