"""Argoverse 2 motion-forecasting reader: scenario parquet + log map JSON -> `Scene`.

One work item per scenario directory (`<input>/<scenario_id>/scenario_<id>.parquet` and
`log_map_archive_<id>.json`). The map is read with av2's own API (`ArgoverseStaticMap.from_json`;
centerlines as `get_lane_segment_centerline` computes them). The track table is read column-wise
with pyarrow and scattered into [A, T] arrays in one vectorised step: the same values that
`av2.datasets.motion_forecasting.scenario_serialization.load_argoverse_scenario_parquet` builds
(the tests check that) without one Python object per state (~10x faster on the track table).
Lane centerlines are av2's `compute_midpoint_line`, computed for all lanes at once (`_centerlines`:
the same floating-point operations, vectorised over the boundaries of equal length, bit for bit
the same points; ~4x faster than one call per lane, which took most of the reading time).

Note: this module is `data_prep.av2`; `av2` below is the installed av2 package (absolute imports).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from av2.datasets.motion_forecasting.data_schema import ObjectType as Av2ObjectType
from av2.geometry.interpolate import NUM_CENTERLINE_INTERP_PTS, compute_midpoint_line
from av2.map.lane_segment import LaneMarkType, LaneType
from av2.map.map_api import ArgoverseStaticMap

from data_prep.source import NOTE_PREFIX, DirectorySource, Failure
from unitraj_awta.scene import (
    ObjectType,
    PolylineType,
    Scene,
    SceneError,
    TrackRole,
    close_polygon,
    map_fields,
)

#: AV2's official current frame: 50 observed steps (5 s) then 60 to predict (6 s), 110 in all.
AV2_CURRENT_INDEX = 49
#: the ego vehicle's track id in every AV2 scenario
AV2_SDC_ID = "AV"

OBJECT_TYPES: dict[str, ObjectType] = {
    Av2ObjectType.VEHICLE.value: ObjectType.VEHICLE,
    Av2ObjectType.BUS.value: ObjectType.VEHICLE,
    Av2ObjectType.PEDESTRIAN.value: ObjectType.PEDESTRIAN,
    Av2ObjectType.CYCLIST.value: ObjectType.CYCLIST,
    Av2ObjectType.MOTORCYCLIST.value: ObjectType.CYCLIST,
    # a parked bicycle is not a cyclist: it cannot be scored and does not move by itself
    Av2ObjectType.RIDERLESS_BICYCLE.value: ObjectType.OTHER,
    Av2ObjectType.STATIC.value: ObjectType.OTHER,
    Av2ObjectType.BACKGROUND.value: ObjectType.OTHER,
    Av2ObjectType.CONSTRUCTION.value: ObjectType.OTHER,
    Av2ObjectType.UNKNOWN.value: ObjectType.OTHER,
}

#: AV2 has no object sizes: (length, width, height) defaults in metres by AV2 type. Length and width
#: of vehicle, pedestrian, cyclist, bus follow ScenarioNet's AV2 converter (what UniTraj trains on).
DEFAULT_SIZES: dict[str, tuple[float, float, float]] = {
    "vehicle": (4.0, 2.0, 1.5),
    "bus": (12.0, 2.5, 3.0),
    "pedestrian": (0.5, 0.5, 1.7),
    "cyclist": (2.0, 0.7, 1.7),
    "motorcyclist": (2.0, 0.8, 1.6),
    "riderless_bicycle": (1.8, 0.6, 1.1),
}
OTHER_SIZE = (1.0, 1.0, 1.0)

LANE_TYPES: dict[str, PolylineType] = {
    LaneType.VEHICLE.value: PolylineType.LANE_SURFACE_STREET,
    LaneType.BUS.value: PolylineType.LANE_SURFACE_STREET,
    LaneType.BIKE.value: PolylineType.LANE_BIKE,
}

_L = PolylineType
MARK_TYPES: dict[str, PolylineType] = {
    LaneMarkType.DASHED_WHITE.value: _L.ROAD_LINE_BROKEN_SINGLE_WHITE,
    LaneMarkType.SOLID_WHITE.value: _L.ROAD_LINE_SOLID_SINGLE_WHITE,
    LaneMarkType.DOUBLE_SOLID_WHITE.value: _L.ROAD_LINE_SOLID_DOUBLE_WHITE,
    # no broken double white in our vocabulary: crossing is allowed, as for a broken single white
    LaneMarkType.DOUBLE_DASH_WHITE.value: _L.ROAD_LINE_BROKEN_SINGLE_WHITE,
    # a double white with one solid side: the nearest restrictive kind
    LaneMarkType.DASH_SOLID_WHITE.value: _L.ROAD_LINE_SOLID_DOUBLE_WHITE,
    LaneMarkType.SOLID_DASH_WHITE.value: _L.ROAD_LINE_SOLID_DOUBLE_WHITE,
    LaneMarkType.DASHED_YELLOW.value: _L.ROAD_LINE_BROKEN_SINGLE_YELLOW,
    LaneMarkType.SOLID_YELLOW.value: _L.ROAD_LINE_SOLID_SINGLE_YELLOW,
    LaneMarkType.DOUBLE_SOLID_YELLOW.value: _L.ROAD_LINE_SOLID_DOUBLE_YELLOW,
    LaneMarkType.DOUBLE_DASH_YELLOW.value: _L.ROAD_LINE_BROKEN_DOUBLE_YELLOW,
    # solid on one side, dashed on the other: WOMD's "passing double yellow"
    LaneMarkType.DASH_SOLID_YELLOW.value: _L.ROAD_LINE_PASSING_DOUBLE_YELLOW,
    LaneMarkType.SOLID_DASH_YELLOW.value: _L.ROAD_LINE_PASSING_DOUBLE_YELLOW,
    LaneMarkType.SOLID_BLUE.value: _L.ROAD_LINE_UNKNOWN,
    LaneMarkType.NONE.value: _L.ROAD_LINE_UNKNOWN,
    LaneMarkType.UNKNOWN.value: _L.ROAD_LINE_UNKNOWN,
}

TRACK_COLUMNS = ("track_id", "object_type", "object_category", "timestep",
                 "position_x", "position_y", "heading", "velocity_x", "velocity_y")
SCENARIO_COLUMNS = ("scenario_id", "start_timestamp", "end_timestamp", "num_timestamps",
                    "focal_track_id", "city")
OPTIONAL_COLUMNS = ("map_id", "slice_id")


def boundary_ids(lane_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map ids of a lane segment's (left, right) boundary polylines: -(2 id + 1), -(2 id + 2).

    AV2's own ids are non-negative, so these never collide with a lane, crosswalk or drivable area.
    """
    lane_ids = np.asarray(lane_ids, np.int64)
    return -(2 * lane_ids + 1), -(2 * lane_ids + 2)


def _read_tracks(parquet: Path) -> dict:
    """Columns of the scenario table as numpy arrays; SceneError names a missing column."""
    with pq.ParquetFile(parquet) as file:  # opened once for schema and data (read_table opens it twice)
        names = set(file.schema_arrow.names)
        for col in TRACK_COLUMNS + SCENARIO_COLUMNS:
            if col not in names:
                raise SceneError(f"missing column {col!r} in {parquet.name}")
        cols = list(TRACK_COLUMNS + SCENARIO_COLUMNS) + [c for c in OPTIONAL_COLUMNS if c in names]
        table = file.read(columns=cols, use_threads=False)  # one small file: threads only cost time
    if table.num_rows == 0:
        raise SceneError(f"no rows in {parquet.name}")
    out = {c: table.column(c).to_numpy() for c in TRACK_COLUMNS}
    out.update({c: table.column(c)[0].as_py() for c in cols if c not in TRACK_COLUMNS})
    return out


def _interp_arcs(polylines: list[np.ndarray], t: int) -> list[np.ndarray | None]:
    """av2's `interp_arc(t, points)` of each [n, 3] polyline, the same operations batched over the
    polylines with the same n; None where n < 2 or the arc length is not a positive finite number
    (av2's function decides those: its own special cases and errors)."""
    out: list[np.ndarray | None] = [None] * len(polylines)
    by_length: dict[int, list[int]] = {}
    for i, p in enumerate(polylines):
        if p.ndim == 2 and len(p) >= 2:
            by_length.setdefault(len(p), []).append(i)
    eq = np.linspace(0, 1, t)
    for n, idx in by_length.items():
        points = np.stack([polylines[i] for i in idx])  # [k, n, d]
        d = np.diff(points, axis=1)
        chord = np.sqrt(np.add.reduce((d.conj() * d).real, axis=2))  # np.linalg.norm(..., axis=1)
        total = np.add.reduce(chord, axis=1)  # np.sum of each row
        ok = np.isfinite(total) & (total > 0)
        if not ok.all():
            keep = np.flatnonzero(ok)
            idx, points, chord, total = [idx[j] for j in keep], points[keep], chord[keep], total[keep]
            if not idx:
                continue
        chord = chord / total[:, None]
        cumarc = np.zeros((len(idx), n))
        cumarc[:, 1:] = np.cumsum(chord, axis=1)
        # np.digitize(eq, cumarc) for non-decreasing bins: how many bins are <= each value
        tbins = (cumarc[:, None, :] <= eq[None, :, None]).sum(axis=2)
        tbins[(tbins <= 0) | (eq <= 0)[None]] = 1
        tbins[(tbins >= n) | (eq >= 1)[None]] = n - 1
        rows = np.arange(len(idx))[:, None]
        s = np.divide(eq[None] - cumarc[rows, tbins - 1], chord[rows, tbins - 1])
        anchors = points[rows, tbins - 1]
        interp = anchors + (points[rows, tbins] - points[rows, tbins - 1]) * s[..., None]
        for j, i in enumerate(idx):
            out[i] = interp[j]
    return out


def _centerlines(lefts: list[np.ndarray], rights: list[np.ndarray]) -> list[np.ndarray]:
    """The centerline of each lane segment from its [n, 3] boundaries: what av2's
    `compute_midpoint_line(left, right, NUM_CENTERLINE_INTERP_PTS)` returns (bit for bit), with z
    added where av2 drops it (a boundary of one point)."""
    left_even = _interp_arcs(lefts, NUM_CENTERLINE_INTERP_PTS)
    right_even = _interp_arcs(rights, NUM_CENTERLINE_INTERP_PTS)
    out = []
    for left, right, le, re in zip(lefts, rights, left_even, right_even):
        if le is not None and re is not None and len(left) != 1 and len(right) != 1:
            out.append((le + re) / 2.0)
        else:  # av2's special cases (a boundary of one point) and errors
            out.append(_centerline_reference(left, right))
    return out


def _centerline_reference(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """One lane's centerline as `static_map.get_lane_segment_centerline(lane_id)` computes it."""
    center, _ = compute_midpoint_line(left, right, NUM_CENTERLINE_INTERP_PTS)
    if center.shape[1] == 2:  # av2 drops z for a lane whose boundary is a single point
        z = np.full((len(center), 1), np.concatenate([left[:, 2], right[:, 2]]).mean())
        center = np.concatenate([center, z], axis=1)
    return center


def _centerlines_reference(lefts: list[np.ndarray], rights: list[np.ndarray]) -> list[np.ndarray]:
    """`_centerlines` one lane at a time (the reference the tests check it against)."""
    return [_centerline_reference(left, right) for left, right in zip(lefts, rights)]


def _map_polylines(map_json: Path, centerlines=_centerlines) -> tuple[list[np.ndarray], list[int], list[int]]:
    """Lane centerlines with their left/right boundaries, crosswalks, drivable areas (sorted by id)."""
    static_map = ArgoverseStaticMap.from_json(map_json)
    polylines: list[np.ndarray] = []
    types: list[int] = []
    ids: list[int] = []
    lane_ids = sorted(static_map.vector_lane_segments)
    lanes = [static_map.vector_lane_segments[lane_id] for lane_id in lane_ids]
    lefts = [lane.left_lane_boundary.xyz for lane in lanes]
    rights = [lane.right_lane_boundary.xyz for lane in lanes]
    # what `static_map.get_lane_segment_centerline(lane_id)` computes, without rebuilding the
    # boundary arrays from their Point objects a second time
    centers = centerlines(lefts, rights)
    left_ids, right_ids = boundary_ids(np.array(lane_ids, np.int64))
    for k, (lane_id, lane) in enumerate(zip(lane_ids, lanes)):
        polylines += [centers[k], lefts[k], rights[k]]
        types += [int(LANE_TYPES.get(lane.lane_type.value, PolylineType.LANE_UNDEFINED)),
                  int(MARK_TYPES.get(lane.left_mark_type.value, PolylineType.ROAD_LINE_UNKNOWN)),
                  int(MARK_TYPES.get(lane.right_mark_type.value, PolylineType.ROAD_LINE_UNKNOWN))]
        ids += [int(lane_id), int(left_ids[k]), int(right_ids[k])]
    for pc_id in sorted(static_map.vector_pedestrian_crossings):
        polylines.append(static_map.vector_pedestrian_crossings[pc_id].polygon)  # closed, 5 points
        types.append(int(PolylineType.CROSSWALK))
        ids.append(int(pc_id))
    for da_id in sorted(static_map.vector_drivable_areas):
        polylines.append(close_polygon(static_map.vector_drivable_areas[da_id].xyz))
        types.append(int(PolylineType.DRIVABLE_AREA))
        ids.append(int(da_id))
    return polylines, types, ids


def scene_from_av2(scenario_parquet: str | os.PathLike, map_json: str | os.PathLike) -> Scene:
    """Convert one AV2 scenario (parquet + its log map JSON) to a validated `Scene`.

    Tracks are ordered by track id (as av2's loader groups them); timestamps are seconds from the
    first frame (the absolute start, in ns, is `meta["start_timestamp_ns"]`). Track z is 0 (AV2
    tracks are 2D) and sizes are per-type defaults (`DEFAULT_SIZES`). Raises `SceneError`.
    """
    return _scene_from_av2(scenario_parquet, map_json, _centerlines)


def _scene_from_av2(scenario_parquet, map_json, centerlines) -> Scene:
    """`scene_from_av2` with lane centerlines from `centerlines` (`_centerlines` or, in the tests,
    `_centerlines_reference`)."""
    parquet, map_json = Path(scenario_parquet), Path(map_json)
    cols = _read_tracks(parquet)
    T = int(cols["num_timestamps"])
    sid = str(cols["scenario_id"])
    # the same interpolation as av2's loader: only start, end and count are stored
    ts_ns = np.linspace(float(cols["start_timestamp"]), float(cols["end_timestamp"]), num=T)
    timestamps = (ts_ns - ts_ns[0]) / 1e9

    track_id = cols["track_id"].astype(str)
    ids, first, row_track = np.unique(track_id, return_index=True, return_inverse=True)
    A = len(ids)
    step = cols["timestep"].astype(np.int64)
    if step.min() < 0 or step.max() >= T:
        bad = int(np.flatnonzero((step < 0) | (step >= T))[0])
        raise SceneError(f"scene {sid!r} (av2): track {str(track_id[bad])!r}: timestep {step[bad]} "
                         f"outside [0, {T})")

    positions = np.zeros((A, T, 3), np.float32)
    velocities = np.zeros((A, T, 2), np.float32)
    headings = np.zeros((A, T), np.float32)
    valid = np.zeros((A, T), bool)
    positions[row_track, step, 0] = cols["position_x"]
    positions[row_track, step, 1] = cols["position_y"]
    velocities[row_track, step, 0] = cols["velocity_x"]
    velocities[row_track, step, 1] = cols["velocity_y"]
    headings[row_track, step] = cols["heading"]
    valid[row_track, step] = True

    av2_types = cols["object_type"].astype(str)[first]
    object_type = np.array([OBJECT_TYPES.get(t, ObjectType.OTHER) for t in av2_types], np.int8)
    size_per_track = np.array([DEFAULT_SIZES.get(t, OTHER_SIZE) for t in av2_types], np.float32).reshape(A, 3)
    sizes = np.where(valid[..., None], size_per_track[:, None, :], np.float32(0))
    category = cols["object_category"].astype(np.int64)[first]
    if category.min() < TrackRole.FRAGMENT or category.max() > TrackRole.FOCAL:
        i = int(np.flatnonzero((category < 0) | (category > 3))[0])
        raise SceneError(f"scene {sid!r} (av2): track {str(ids[i])!r}: unknown object_category {category[i]}")
    role = category.astype(np.int8)  # AV2's TrackCategory numbering is ours

    if not map_json.is_file():
        raise SceneError(f"missing map JSON {map_json.name} in {map_json.parent}")
    try:
        polylines, types, map_ids = _map_polylines(map_json, centerlines)
    except (TypeError, AttributeError, KeyError, ValueError) as e:
        raise SceneError(f"scene {sid!r} (av2): {_map_json_problem(map_json) or f'unreadable map: {e!r}'}") from None

    meta = {"city": str(cols["city"]), "focal_track_id": str(cols["focal_track_id"]),
            "start_timestamp_ns": float(ts_ns[0])}
    focal = str(cols["focal_track_id"])
    if focal and focal not in set(ids.tolist()):  # the scene is kept (its scored tracks still count)
        meta[NOTE_PREFIX + "focal_track_without_rows"] = f"focal track {focal!r} has no rows in {parquet.name}"
    if cols.get("map_id") is not None:
        meta["map_id"] = str(cols["map_id"])
    if cols.get("slice_id") is not None:
        meta["slice_id"] = str(cols["slice_id"])
    return Scene(
        scenario_id=sid,
        source="av2",
        timestamps=timestamps.astype(np.float64),
        current_index=min(AV2_CURRENT_INDEX, T - 1),  # a shorter scenario (not AV2's own) ends earlier
        track_ids=ids.astype(str),
        object_type=object_type,
        role=role,
        is_sdc=ids == AV2_SDC_ID,
        to_predict=(role == TrackRole.FOCAL) | (role == TrackRole.SCORED),
        positions=positions,
        headings=headings,
        velocities=velocities,
        sizes=sizes.astype(np.float32),
        valid=valid,
        **map_fields(polylines, types, map_ids),
        meta=meta,
    ).validate()


_MAP_SECTIONS = ("lane_segments", "pedestrian_crossings", "drivable_areas")


def _map_json_problem(map_json: Path) -> str | None:
    """Why a log map JSON is not the object av2 reads (None if its top level looks right); only called
    after av2's reader failed, to name the fault instead of a bare TypeError."""
    import json

    try:
        data = json.loads(map_json.read_text())
    except (OSError, ValueError) as e:
        return f"map JSON {map_json.name}: not valid JSON ({e})"
    if not isinstance(data, dict):
        return f"map JSON {map_json.name}: expected an object with {list(_MAP_SECTIONS)}, got a {type(data).__name__}"
    for key in _MAP_SECTIONS:
        if key in data and not isinstance(data[key], dict):
            return f"map JSON {map_json.name}: {key!r} must be an object of id -> entry, got a {type(data[key]).__name__}"
    missing = [k for k in _MAP_SECTIONS[:1] if k not in data]
    return f"map JSON {map_json.name}: missing {missing}" if missing else None


def _scenario_files(directory: Path) -> tuple[Path | None, Path]:
    """(scenario parquet or None, expected map JSON path) of one scenario directory."""
    sid = directory.name
    parquet = directory / f"scenario_{sid}.parquet"
    if not parquet.is_file():
        found = sorted(directory.glob("scenario_*.parquet"))
        parquet = found[0] if found else None
    if parquet is not None:
        sid = parquet.stem[len("scenario_"):]
    return parquet, directory / f"log_map_archive_{sid}.json"


class Av2Source(DirectorySource):
    """An AV2 split directory (e.g. `train/`) of scenario directories; one work item per scenario.

    `input_dir` may also be a single scenario directory.
    """

    name = "av2"
    items_per_shard = 64

    def work_items(self) -> list[str]:
        root = self.input_dir
        if root.is_file():
            raise NotADirectoryError(f"AV2 input must be a split directory (of scenario directories) or one "
                                     f"scenario directory, not a file: {root}")
        if not root.is_dir():
            raise FileNotFoundError(f"AV2 input directory does not exist: {root}")
        if any(root.glob("scenario_*.parquet")):
            return [str(root)]
        items = sorted(e.path for e in os.scandir(root) if e.is_dir() and not e.name.startswith("."))
        if not items:
            raise ValueError(f"AV2 input directory has no scenario directories: {root}")
        return items

    def read(self, item: str) -> Iterator[Scene | Failure]:
        directory = Path(item)
        record = directory.name

        def scene_or_missing() -> Scene | Failure:
            parquet, map_json = _scenario_files(directory)
            if parquet is None:
                return Failure(item, record, f"missing scenario parquet (scenario_*.parquet) in {directory}")
            if not map_json.is_file():
                return Failure(item, record, f"missing map JSON {map_json.name} in {directory}")
            return scene_from_av2(parquet, map_json)

        # a corrupt parquet or JSON, ...: a counted failure
        yield self.guarded(item, record, scene_or_missing)
