"""Plausibility limits on a scene's values, checked before any sample is built (docs/failures.md).

A finite but absurd coordinate (1e30 m, from a corrupt file or a unit bug) passes `Scene.validate`,
becomes a sample and turns every weight NaN at the first training step. These limits are far
beyond any real driving scene (UTM northings stay below 1e7 m), so only broken values hit them.
"""

from __future__ import annotations

import numpy as np

from unitraj_awta.scene import Scene

#: |x|, |y|, |z| of track positions and map points, metres
MAX_ABS_COORDINATE = 1.0e7
#: |vx|, |vy|, metres per second
MAX_ABS_VELOCITY = 1.0e3
#: length, width, height, metres
MAX_SIZE = 1.0e3


def _fmt(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in values) + "]"


def out_of_range(scene: Scene) -> str | None:
    """The first value of `scene` outside the limits, as a reason naming the track and frame (or the
    map polyline); None when all valid values are plausible."""
    checks = (("position", scene.positions, MAX_ABS_COORDINATE), ("velocity", scene.velocities, MAX_ABS_VELOCITY),
              ("size", scene.sizes, MAX_SIZE))
    for name, arr, limit in checks:
        if arr.size == 0:
            continue
        bad = scene.valid & (np.abs(arr).reshape(*scene.valid.shape, -1) > limit).any(-1)
        if bad.any():
            i, t = (int(v) for v in np.argwhere(bad)[0])
            value = _fmt(np.atleast_1d(arr[i, t]))
            return (f"{name} out of range: track {str(scene.track_ids[i])!r} frame {t} has {value} "
                    f"(limit {limit:g}); {int(bad.sum())} such value(s) in the scene")
    if scene.map_points.size:
        bad_pts = (np.abs(scene.map_points) > MAX_ABS_COORDINATE).any(-1)
        if bad_pts.any():
            p = int(np.flatnonzero(bad_pts)[0])
            k = int(np.searchsorted(scene.map_offsets, p, side="right") - 1)
            return (f"map point out of range: polyline {int(scene.map_ids[k])} has {_fmt(scene.map_points[p])} "
                    f"(limit {MAX_ABS_COORDINATE:g}); {int(bad_pts.sum())} such point(s) in the scene")
    return None
