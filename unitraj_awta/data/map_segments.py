"""A scene's map pieces (`MapSegments`) and the array operations on polylines the map rules share.

Polylines and pieces are flat: points [P, 3] with offsets [L + 1] (polyline i is points[offsets[i]:
offsets[i + 1]]). The rules that choose a sample's pieces are in `map_selection` (ours) and
`unitraj_map` (UniTraj's).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from unitraj_awta.geometry import rotate_into_frame


@dataclass
class MapSegments:
    """Map pieces of a scene, shared by all its samples (the cache stores them once per scene).

    points: [Q, 3] float32, x, y relative to `center` and absolute z (float32 keeps mm precision);
    offsets: [G + 1] int64; types: [G] int8; center: [2] float64 world x, y.
    """

    points: np.ndarray
    offsets: np.ndarray
    types: np.ndarray
    center: np.ndarray

    @cached_property
    def _circles(self) -> tuple[np.ndarray, np.ndarray]:
        return bounding_circles(self.points[:, :2].astype(np.float64), self.offsets)

    @property
    def seg_centers(self) -> np.ndarray:
        """[G, 2] float64 bounding-circle centres (relative to `center`), for a cheap per-sample
        pre-selection before the exact distances (computed on first use: only the "resample" rule
        reads them)."""
        return self._circles[0]

    @property
    def seg_radii(self) -> np.ndarray:
        """[G] float64 bounding-circle radii (see `seg_centers`)."""
        return self._circles[1]

    @classmethod
    def empty(cls) -> MapSegments:
        """No pieces (a scene without map points, or no agent to select for)."""
        return cls(points=np.zeros((0, 3), np.float32), offsets=np.zeros(1, np.int64), types=np.zeros(0, np.int8),
                   center=np.zeros(2))

    @classmethod
    def from_world(cls, points: np.ndarray, offsets: np.ndarray, types: np.ndarray, center: np.ndarray
                   ) -> MapSegments:
        """Pieces of world points [Q, 3] (offsets [G + 1], types [G]) stored relative to `center` [2]."""
        return cls.from_world_columns(points[:, 0], points[:, 1], points[:, 2], offsets, types, center)

    @classmethod
    def from_world_columns(cls, x: np.ndarray, y: np.ndarray, z: np.ndarray, offsets: np.ndarray,
                           types: np.ndarray, center: np.ndarray) -> MapSegments:
        """`from_world` of the points' columns x, y, z [Q] (x, y taken relative to `center` in float64)."""
        rel = np.empty((x.shape[0], 3), np.float32)
        rel[:, 0] = np.subtract(x, center[0], dtype=np.float64)
        rel[:, 1] = np.subtract(y, center[1], dtype=np.float64)
        rel[:, 2] = z
        return cls(points=rel, offsets=offsets, types=types.astype(np.int8), center=center)


def bounding_circles(xy: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """xy: [Q, 2], offsets: [G + 1] -> (centres [G, 2] = mean point, radii [G]); empty pieces get 0."""
    G = offsets.shape[0] - 1
    counts = np.diff(offsets)
    mid, rad = np.zeros((G, 2)), np.zeros(G)
    full = np.flatnonzero(counts > 0)
    if full.size:
        starts = offsets[:-1][full]
        mid[full] = np.add.reduceat(xy, starts, axis=0)[: full.size] / counts[full, None]
        d = np.linalg.norm(xy - np.repeat(mid, counts, axis=0), axis=1)
        rad[full] = np.maximum.reduceat(d, starts)[: full.size]
    return mid, rad


def map_to_agent_frame(points: np.ndarray, center: np.ndarray, origin: np.ndarray, origin_z: float
                       ) -> np.ndarray:
    """Scene-map points [Q, 3] (relative to `center`) -> [Q, 3] float32 in the agent frame.

    The one place this transform is computed, so the cache can store a scene's map once and rebuild
    every sample's map bit-identically at load time.
    """
    out = np.empty(points.shape, np.float32)
    out[:, :2] = rotate_into_frame(points[:, :2].astype(np.float64) + (center - origin[:2]),
                                   np.cos(origin[2]), np.sin(origin[2]))
    out[:, 2] = points[:, 2].astype(np.float64) - origin_z
    return out


def gather_segments(offsets: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Point indices of the segments `index` (in that order) and their new offsets [len(index) + 1]."""
    counts = (offsets[1:] - offsets[:-1])[index]
    new_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    starts = np.repeat(offsets[:-1][index] - new_offsets[:-1], counts)
    return starts + np.arange(new_offsets[-1]), new_offsets


def resample_polylines(points: np.ndarray, offsets: np.ndarray, spacing: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Resample each polyline at `spacing` metres along its arc (endpoints kept), vectorised.

    points: [P, 3], offsets: [L + 1]. Returns (new_points [Q, 3], new_offsets [L + 1]).
    Single-point polylines (stop signs) stay one point; z is interpolated, not dropped.
    """
    L = offsets.shape[0] - 1
    if L == 0 or points.shape[0] == 0:
        return np.zeros((0, 3), np.float32), np.zeros(L + 1, np.int64)
    pts = points.astype(np.float64)
    counts = np.diff(offsets)
    poly_of_point = np.repeat(np.arange(L), counts)
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    same = poly_of_point[1:] == poly_of_point[:-1]
    # links between polylines get a length that no query lands inside
    link = np.where(same, step, spacing * 4.0 + 1.0)
    gs = np.concatenate([[0.0], np.cumsum(link)])
    start = gs[offsets[:-1]]
    length = np.where(counts > 0, gs[np.maximum(offsets[1:] - 1, 0)] - start, 0.0)
    n_regular = np.floor(length / spacing + 1e-9).astype(np.int64) + 1
    has_tail = (length - (n_regular - 1) * spacing) > 1e-6
    n_out = np.where(counts > 0, n_regular + has_tail, 0)
    new_offsets = np.concatenate([[0], np.cumsum(n_out)]).astype(np.int64)
    poly_of_q = np.repeat(np.arange(L), n_out)
    k = np.arange(new_offsets[-1]) - new_offsets[poly_of_q]
    s_local = np.minimum(k * spacing, length[poly_of_q])
    q = start[poly_of_q] + s_local
    j = np.clip(np.searchsorted(gs, q, side="right") - 1, 0, max(pts.shape[0] - 2, 0))
    if pts.shape[0] == 1:
        return pts.astype(np.float32).repeat(new_offsets[-1], 0), new_offsets
    # never interpolate across into the next polyline
    last_idx = offsets[1:][poly_of_q] - 1
    j = np.minimum(j, np.maximum(last_idx - 1, offsets[:-1][poly_of_q]))
    single = counts[poly_of_q] == 1
    denom = np.maximum(gs[j + 1] - gs[j], 1e-9)
    t = np.clip((q - gs[j]) / denom, 0.0, 1.0)[:, None]
    out = pts[j] * (1 - t) + pts[np.minimum(j + 1, pts.shape[0] - 1)] * t
    out[single] = pts[offsets[:-1][poly_of_q[single]]]
    return out.astype(np.float32), new_offsets


def scene_center(xy: np.ndarray) -> np.ndarray:
    """[Q, 2] world points (C-ordered) -> [2] their mean in whole metres (keeps the relative coordinates
    exact to represent); the origin when there are none.

    The sums run point after point, as `xy.mean(0)` does along a C-ordered array's slow axis (numpy
    sums pairwise along the fast axis only), in a fifth of its time."""
    if not xy.shape[0]:
        return np.zeros(2)
    sums = np.array([np.cumsum(xy[:, 0])[-1], np.cumsum(xy[:, 1])[-1]])
    return np.round(sums / xy.shape[0], 0)
