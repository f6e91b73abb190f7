# The CPU runs' sample (data=synthetic, the WTA study): 64 polylines, resampled along each lane (ours; the
# study's numbers were made with it).
defaults:
  - wayformer
  - _self_
max_polylines: 64
map_selection: resample
