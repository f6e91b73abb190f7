# UniTraj's Wayformer sample (docs/method.md §8): 32 agents x 384 polylines x 30 points, the box map.
# Sample presets hold what shapes a sample (SampleConfig); conf/data/*.yaml picks one and sets the window
# (current_frame). Training: `data/sample=mtr`; preprocessing reads the same files: `python -m data_prep
# av2 --preset mtr` (data_prep/presets.py composes data=<source> data/sample=<preset>).
past_len: 21
future_len: 60
current_frame: null       # the dataset's window, set by conf/data/*.yaml; null = the dataset's official frame
max_agents: 32
max_polylines: 384
max_points: 30
point_spacing: 0.5
map_range: 100.0
center_offset: [30.0, 0.0]
object_types: [VEHICLE]
agent_filter: unitraj     # scenes without a to-predict list: UniTraj's whole-scene rule; window = ours
min_valid_ratio: 0.5
min_vehicle_motion: 2.0
map_selection: box        # UniTraj's Wayformer map; split = its MTR map (the mtr preset); resample = ours
break_distance: 1.0       # split: a longer gap between consecutive points starts a new polyline
