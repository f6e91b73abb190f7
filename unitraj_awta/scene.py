"""`Scene`: one world-frame driving scene as a struct of numpy arrays, and the type vocabularies.

Every reader (AV2, WOMD, ScenarioNet, synthetic) produces a `Scene`; the sample builder
(`unitraj_awta.data.samples`) consumes it. Nothing here knows a file format or a model.

Shapes use A = number of tracks, T = number of frames, L = number of map polylines,
P = total number of map points, S = number of traffic-light signals.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


class ObjectType(IntEnum):
    """Agent types (WOMD's numbering)."""

    UNSET = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    CYCLIST = 3
    OTHER = 4


class PolylineType(IntEnum):
    """Unified map vocabulary of 20 polyline types.

    Indices 1-3, 6-13 and 15-19 follow UniTraj / WOMD so one-hot features stay comparable;
    the gaps hold kinds UniTraj folds into others (driveways, unknown road lines, drivable areas).
    """

    LANE_UNDEFINED = 0
    LANE_FREEWAY = 1
    LANE_SURFACE_STREET = 2
    LANE_BIKE = 3
    DRIVEWAY = 4
    ROAD_LINE_UNKNOWN = 5
    ROAD_LINE_BROKEN_SINGLE_WHITE = 6
    ROAD_LINE_SOLID_SINGLE_WHITE = 7
    ROAD_LINE_SOLID_DOUBLE_WHITE = 8
    ROAD_LINE_BROKEN_SINGLE_YELLOW = 9
    ROAD_LINE_BROKEN_DOUBLE_YELLOW = 10
    ROAD_LINE_SOLID_SINGLE_YELLOW = 11
    ROAD_LINE_SOLID_DOUBLE_YELLOW = 12
    ROAD_LINE_PASSING_DOUBLE_YELLOW = 13
    DRIVABLE_AREA = 14
    ROAD_EDGE_BOUNDARY = 15
    ROAD_EDGE_MEDIAN = 16
    STOP_SIGN = 17
    CROSSWALK = 18
    SPEED_BUMP = 19


NUM_POLYLINE_TYPES = len(PolylineType)
LANE_TYPES = frozenset({PolylineType.LANE_UNDEFINED, PolylineType.LANE_FREEWAY,
                        PolylineType.LANE_SURFACE_STREET, PolylineType.LANE_BIKE})


class TrackRole(IntEnum):
    """AV2-style track category; other datasets use SCORED for to-predict tracks, UNSCORED otherwise."""

    FRAGMENT = 0
    UNSCORED = 1
    SCORED = 2
    FOCAL = 3


class SignalState(IntEnum):
    """Traffic-light state (WOMD's `TrafficSignalLaneState.State` numbering)."""

    UNKNOWN = 0
    ARROW_STOP = 1
    ARROW_CAUTION = 2
    ARROW_GO = 3
    STOP = 4
    CAUTION = 5
    GO = 6
    FLASHING_STOP = 7
    FLASHING_CAUTION = 8


class SceneError(ValueError):
    """A scene (or a raw record) that cannot be used; the message names the field and the track."""


@dataclass
class Scene:
    """One scene in the world frame.

    Attributes:
        scenario_id: dataset's scenario id.
        source: "av2" | "womd" | "scenarionet" | "synthetic" | ...
        timestamps: [T] float64 seconds.
        current_index: index of the "current" frame in the dataset's own convention
            (AV2 49, WOMD 10); the sample builder may use another (config).
        track_ids: [A] str.
        object_type: [A] int8, `ObjectType`.
        role: [A] int8, `TrackRole`.
        is_sdc: [A] bool, the ego / autonomous vehicle.
        to_predict: [A] bool, the dataset's own list of agents to forecast (may be all False).
        positions: [A, T, 3] float32 x, y, z (m).
        headings: [A, T] float32 yaw (rad).
        velocities: [A, T, 2] float32 vx, vy (m/s).
        sizes: [A, T, 3] float32 length, width, height (m).
        valid: [A, T] bool.
        map_points: [P, 3] float32, all polylines' points concatenated.
        map_offsets: [L + 1] int64, polyline i is map_points[map_offsets[i]:map_offsets[i+1]].
        map_types: [L] int8, `PolylineType`.
        map_ids: [L] int64.
        signal_lane_ids: [S] int64 (optional), lane controlled by each signal.
        signal_states: [T, S] int8 `SignalState` (optional).
        signal_points: [S, 3] float32 stop points (optional).
        objects_of_interest: [A] bool (optional, WOMD).
        mode_label: [A] int (optional, synthetic): the branch each track took, 0 = most likely.
        meta: free-form str -> str/float metadata (city, map id, ...).
    """

    scenario_id: str
    source: str
    timestamps: np.ndarray
    current_index: int
    track_ids: np.ndarray
    object_type: np.ndarray
    role: np.ndarray
    is_sdc: np.ndarray
    to_predict: np.ndarray
    positions: np.ndarray
    headings: np.ndarray
    velocities: np.ndarray
    sizes: np.ndarray
    valid: np.ndarray
    map_points: np.ndarray
    map_offsets: np.ndarray
    map_types: np.ndarray
    map_ids: np.ndarray
    signal_lane_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    signal_states: np.ndarray | None = None
    signal_points: np.ndarray | None = None
    objects_of_interest: np.ndarray | None = None
    mode_label: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def num_tracks(self) -> int:
        return int(self.positions.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.timestamps.shape[0])

    @property
    def num_polylines(self) -> int:
        return int(self.map_types.shape[0])

    def polyline(self, i: int) -> np.ndarray:
        """[n_i, 3] points of polyline i."""
        return self.map_points[self.map_offsets[i]:self.map_offsets[i + 1]]

    def validate(self) -> Scene:
        """Check shapes, dtypes and values; raise `SceneError` naming the field (and track) at fault.

        Returns self so readers can `return Scene(...).validate()`.
        """
        where = f"scene {str(self.scenario_id)!r} ({self.source})"  # str: not np.str_('...')
        A, T = self.positions.shape[:2] if self.positions.ndim == 3 else (-1, -1)
        if self.positions.ndim != 3 or self.positions.shape[2] != 3:
            raise SceneError(f"{where}: positions must be [A, T, 3], got {self.positions.shape}")
        expect = {
            "timestamps": (T,), "track_ids": (A,), "object_type": (A,), "role": (A,), "is_sdc": (A,),
            "to_predict": (A,), "headings": (A, T), "velocities": (A, T, 2), "sizes": (A, T, 3),
            "valid": (A, T),
        }
        for name, shape in expect.items():
            got = getattr(self, name).shape
            if got != shape:
                raise SceneError(f"{where}: {name} must have shape {shape}, got {got}")
        for name in ("objects_of_interest", "mode_label"):
            arr = getattr(self, name)
            if arr is not None and arr.shape != (A,):
                raise SceneError(f"{where}: {name} must have shape {(A,)}, got {arr.shape}")
        if not 0 <= self.current_index < max(T, 1):
            raise SceneError(f"{where}: current_index {self.current_index} outside [0, {T})")
        if self.valid.dtype != np.bool_:
            raise SceneError(f"{where}: valid must be bool, got {self.valid.dtype}")
        bad_types = ~np.isin(self.object_type, [int(t) for t in ObjectType])
        if bad_types.any():
            i = int(np.flatnonzero(bad_types)[0])
            raise SceneError(f"{where}: track {str(self.track_ids[i])!r}: unknown object type {self.object_type[i]}")
        for name in ("positions", "headings", "velocities", "sizes"):
            arr = getattr(self, name)
            if np.isfinite(arr).all():  # the common case, without the slow per-frame reduction
                continue
            finite = np.isfinite(arr).reshape(A, T, -1).all(-1)
            bad = self.valid & ~finite
            if bad.any():
                i, t = (int(v) for v in np.argwhere(bad)[0])
                raise SceneError(
                    f"{where}: track {str(self.track_ids[i])!r}: non-finite {name} in valid frame {t}")
        L = self.map_types.shape[0]
        if self.map_offsets.shape != (L + 1,) or self.map_ids.shape != (L,):
            raise SceneError(f"{where}: map_offsets must be [L+1] and map_ids [L] for L={L} polylines")
        if L and (self.map_offsets[0] != 0 or self.map_offsets[-1] != self.map_points.shape[0]
                  or np.any(np.diff(self.map_offsets) < 0)):
            raise SceneError(f"{where}: map_offsets do not partition the {self.map_points.shape[0]} points")
        if self.map_points.ndim != 2 or self.map_points.shape[1] != 3:
            raise SceneError(f"{where}: map_points must be [P, 3], got {self.map_points.shape}")
        if not np.isfinite(self.map_points).all():
            i = int(np.searchsorted(self.map_offsets, np.argwhere(~np.isfinite(self.map_points))[0, 0],
                                    side="right") - 1)
            raise SceneError(f"{where}: polyline {self.map_ids[i]}: non-finite map point")
        bad_map = ~np.isin(self.map_types, [int(t) for t in PolylineType])
        if bad_map.any():
            i = int(np.flatnonzero(bad_map)[0])
            raise SceneError(f"{where}: polyline {self.map_ids[i]}: unknown polyline type {self.map_types[i]}")
        if self.signal_states is not None and self.signal_states.shape != (T, self.signal_lane_ids.shape[0]):
            raise SceneError(f"{where}: signal_states must be [T, S]")
        return self


def polylines_to_arrays(polylines: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate a list of [n_i, 2|3] polylines into (map_points [P, 3] float32, map_offsets [L+1])."""
    if polylines and all(type(p) is np.ndarray and p.ndim == 2 and p.shape[1] in (2, 3) and p.dtype.char in "fd"
                         for p in polylines):
        return _stack_polylines(polylines)
    pts = []
    for p in polylines:
        p = np.asarray(p, dtype=np.float32).reshape(-1, p.shape[-1] if np.ndim(p) == 2 else 3)
        if p.shape[1] == 2:
            p = np.concatenate([p, np.zeros((p.shape[0], 1), np.float32)], axis=1)
        pts.append(p[:, :3])
    offsets = np.zeros(len(pts) + 1, np.int64)
    if pts:
        offsets[1:] = np.cumsum([p.shape[0] for p in pts])
    points = np.concatenate(pts, axis=0) if pts else np.zeros((0, 3), np.float32)
    return points.astype(np.float32), offsets


def _stack_polylines(polylines: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """`polylines_to_arrays` of float32 / float64 [n_i, 2|3] arrays, one copy per run of polylines of
    the same width (the same values: each point rounded once to float32, z = 0 where absent)."""
    counts = np.array([p.shape[0] for p in polylines], np.int64)
    offsets = np.zeros(len(polylines) + 1, np.int64)
    offsets[1:] = np.cumsum(counts)
    width = np.array([p.shape[1] for p in polylines])
    points = np.zeros((int(offsets[-1]), 3), np.float32)
    bounds = [0, *(np.flatnonzero(width[1:] != width[:-1]) + 1).tolist(), len(polylines)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        points[offsets[a]:offsets[b], :width[a]] = np.concatenate(polylines[a:b], axis=0)
    return points, offsets


def map_fields(polylines: list[np.ndarray], types, ids) -> dict[str, np.ndarray]:
    """The map fields of a `Scene` from a reader's polylines ([n_i, 2|3] each) and their types and ids:
    map_points [P, 3] float32, map_offsets [L + 1] int64, map_types [L] int8, map_ids [L] int64."""
    points, offsets = polylines_to_arrays(polylines)
    return {"map_points": points, "map_offsets": offsets, "map_types": np.asarray(types, np.int8).reshape(-1),
            "map_ids": np.asarray(ids, np.int64).reshape(-1)}


def close_polygon(poly: np.ndarray) -> np.ndarray:
    """[n, D] polygon with its first point repeated at the end (unless it already is, or n < 2)."""
    if len(poly) >= 2 and not np.array_equal(poly[0], poly[-1]):
        return np.concatenate([poly, poly[:1]], axis=0)
    return poly
