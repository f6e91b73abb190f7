"""A sample's map: which pieces of the scene's polylines each agent-centric sample keeps.

Three rules (`SampleConfig.map_selection`), each computed once per scene for all its agents to predict:

- ``"box"`` — UniTraj's Wayformer rule (its `get_map_data`): polylines are not split; each agent keeps
  the runs of a polyline's points that lie inside a square of half-side `map_range` centred on the point
  `center_offset` ahead of it, a run longer than `max_points` thinned to `max_points` evenly spaced
  points, and the `max_polylines` runs nearest (mean point distance) to that point.
- ``"split"`` — UniTraj's MTR rule (its `get_manually_split_map_data`): polylines are cut where two
  consecutive points are more than `break_distance` apart and into pieces of `max_points`; each agent
  keeps the `max_polylines` pieces whose mean point is nearest to the point ahead, at any range.
- ``"resample"`` — ours: every polyline resampled at `point_spacing` (endpoints kept) and cut into
  pieces of `max_points`; the nearest pieces to the point ahead among those within `map_range`.

UniTraj's two rules are in `unitraj_map` (with how UniTraj makes its map points), the pieces and the
array operations on them in `map_segments`. The scene's map is stored once (`MapSegments`, the union
of the pieces its samples keep) and each sample holds the indices of its pieces, so the cache stores a
scene's map once.
"""

from __future__ import annotations

import numpy as np

from unitraj_awta.data.map_segments import (
    MapSegments,
    bounding_circles,
    gather_segments,
    map_to_agent_frame,
    resample_polylines,
    scene_center,
)
from unitraj_awta.data.unitraj_map import select_box, select_split
from unitraj_awta.scene import Scene

MAP_SELECTIONS = ("box", "split", "resample")


def build_map_segments(scene: Scene, cfg, keep: np.ndarray | None = None) -> MapSegments:
    """Resample the scene's polylines (those in `keep`, default all) and cut them into segments of at
    most `cfg.max_points` points."""
    idx = np.arange(scene.num_polylines) if keep is None else np.flatnonzero(keep)
    point_idx, src_offs = gather_segments(scene.map_offsets, idx)
    pts, offs = resample_polylines(scene.map_points[point_idx], src_offs, cfg.point_spacing)
    counts = np.diff(offs)
    n_seg = -(-counts // cfg.max_points)  # ceil
    seg_poly = np.repeat(np.arange(counts.shape[0]), n_seg)
    seg_first = np.concatenate([[0], np.cumsum(n_seg)])[:-1]
    seg_rank = np.arange(seg_poly.shape[0]) - np.repeat(seg_first, n_seg)
    seg_start = offs[:-1][seg_poly] + seg_rank * cfg.max_points
    seg_end = np.minimum(seg_start + cfg.max_points, offs[1:][seg_poly])
    seg_offsets = np.concatenate([[0], np.cumsum(seg_end - seg_start)]).astype(np.int64)
    # segments are contiguous slices in order, so the points array is unchanged
    return MapSegments.from_world(pts, seg_offsets, scene.map_types[idx[seg_poly]],
                                  scene_center(pts[:, :2].astype(np.float64)))


def select_resample(scene: Scene, cfg, origins: np.ndarray) -> tuple[MapSegments, list[np.ndarray]]:
    """Our map for each agent frame: nearest resampled segments to the point ahead, within range."""
    R = float(cfg.map_range)
    raw_mid, raw_rad = bounding_circles(scene.map_points[:, :2].astype(np.float64), scene.map_offsets)
    reach = np.zeros(scene.num_polylines, bool)
    for o in origins:  # a segment within range of an agent belongs to a polyline within range
        reach |= np.linalg.norm(raw_mid - o[:2], axis=1) - raw_rad <= R + 1e-3
    segments = build_map_segments(scene, cfg, keep=reach)
    ax, ay = cfg.center_offset
    chosen_per_agent = []
    for origin in origins:
        rel_agent = origin[:2] - segments.center
        near = np.linalg.norm(segments.seg_centers - rel_agent, axis=1) - segments.seg_radii
        cand = np.flatnonzero(near <= R + 1e-3)
        if cand.size == 0:
            chosen_per_agent.append(np.zeros(0, np.int64))
            continue
        point_idx, cand_off = gather_segments(segments.offsets, cand)
        local = map_to_agent_frame(segments.points[point_idx], segments.center,
                                   np.asarray(origin, np.float64), 0.0)
        lx, ly = local[:, 0].astype(np.float64), local[:, 1].astype(np.float64)
        starts = cand_off[:-1]
        seg_d = np.minimum.reduceat((lx - ax) ** 2 + (ly - ay) ** 2, starts)
        seg_near = np.minimum.reduceat(lx ** 2 + ly ** 2, starts)
        ok = np.flatnonzero(seg_near <= R ** 2)
        chosen = ok[np.argsort(seg_d[ok], kind="stable")][: cfg.max_polylines]
        chosen.sort()  # keep map order stable (input order) among the chosen
        chosen_per_agent.append(cand[chosen])
    return segments, chosen_per_agent


SELECTORS = {"box": select_box, "split": select_split, "resample": select_resample}


def select_maps(scene: Scene, cfg, origins: np.ndarray) -> tuple[MapSegments, list[np.ndarray]]:
    """The scene's map pieces and, per agent frame in `origins` [n, 3], the indices of its pieces."""
    if scene.map_points.shape[0] == 0 or origins.shape[0] == 0:
        return MapSegments.empty(), [np.zeros(0, np.int64) for _ in range(origins.shape[0])]
    return SELECTORS[cfg.map_selection](scene, cfg, np.asarray(origins, np.float64))
