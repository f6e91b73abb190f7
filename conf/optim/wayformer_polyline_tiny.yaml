# wayformer_polyline_tiny trains as wayformer_tiny (Wayformer's schedule shape, CPU-size peak)
defaults:
  - wayformer_tiny
