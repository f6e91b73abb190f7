# The CPU runs' sample (data=synthetic, the WTA study): the nearest 64 lane segments, each resampled along
# its lane every 2.5 m into 6 points (12.5 m a segment; ours). The synthetic lanes are smooth arcs, so 2.5 m
# loses no branch, and a sample has ~380 map tokens instead of ~1,900 at UniTraj's 0.5 m x 30: Wayformer-tiny
# trains 2.7x the samples per CPU-second (benchmarks/bench_train_speed.py), and the 10-epoch default ended at
# 7.6 m minFDE6 instead of 10.1 (seeds 0-2, same steps; docs/method.md §7.11).
defaults:
  - wayformer
  - _self_
max_polylines: 64
max_points: 6
point_spacing: 2.5
map_selection: resample
