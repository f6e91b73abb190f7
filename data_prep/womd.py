"""Waymo Open Motion Dataset reader: TFRecords of `waymo.open_dataset.Scenario` protos -> `Scene`.

Records are framed by our own reader (`data_prep.tfrecord`), which checks both CRC32C checksums of
every record; only the protos of `waymo_open_dataset` are used (they need `protobuf`, not TensorFlow).

Work items are single records, "path#<byte offset>", found by scanning the framing of each file.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Iterator

import numpy as np
from google.protobuf.message import DecodeError
from waymo_open_dataset.protos import scenario_pb2

from data_prep.source import Failure, SceneSource
from data_prep.tfrecord import RecordError, index_records, read_record_at
from unitraj_awta.scene import ObjectType, PolylineType, Scene, SceneError, TrackRole

#: WOMD's official current frame (1.1 s of history at 10 Hz); the proto carries it too.
WOMD_CURRENT_INDEX = 10

# Waymo enums -> ours. Lane and road-line numbering differ from `PolylineType`, so map explicitly.
LANE_TYPES = {
    0: PolylineType.LANE_UNDEFINED,
    1: PolylineType.LANE_FREEWAY,
    2: PolylineType.LANE_SURFACE_STREET,
    3: PolylineType.LANE_BIKE,
}
ROAD_LINE_TYPES = {
    0: PolylineType.ROAD_LINE_UNKNOWN,
    1: PolylineType.ROAD_LINE_BROKEN_SINGLE_WHITE,
    2: PolylineType.ROAD_LINE_SOLID_SINGLE_WHITE,
    3: PolylineType.ROAD_LINE_SOLID_DOUBLE_WHITE,
    4: PolylineType.ROAD_LINE_BROKEN_SINGLE_YELLOW,
    5: PolylineType.ROAD_LINE_BROKEN_DOUBLE_YELLOW,
    6: PolylineType.ROAD_LINE_SOLID_SINGLE_YELLOW,
    7: PolylineType.ROAD_LINE_SOLID_DOUBLE_YELLOW,
    8: PolylineType.ROAD_LINE_PASSING_DOUBLE_YELLOW,
}
# We have no "unknown road edge": an edge of unknown kind is still a physical boundary.
ROAD_EDGE_TYPES = {
    0: PolylineType.ROAD_EDGE_BOUNDARY,
    1: PolylineType.ROAD_EDGE_BOUNDARY,
    2: PolylineType.ROAD_EDGE_MEDIAN,
}
POLYGON_TYPES = {
    "crosswalk": PolylineType.CROSSWALK,
    "speed_bump": PolylineType.SPEED_BUMP,
    "driveway": PolylineType.DRIVEWAY,
}


def _points(msgs) -> np.ndarray:
    """[n, 3] float64 from a repeated MapPoint."""
    return np.array([(p.x, p.y, p.z) for p in msgs], dtype=np.float64).reshape(-1, 3)


def _closed(poly: np.ndarray) -> np.ndarray:
    """The polygon with its first point repeated at the end (WOMD polygons are implicitly closed)."""
    if len(poly) >= 2 and not np.array_equal(poly[0], poly[-1]):
        return np.concatenate([poly, poly[:1]], axis=0)
    return poly


def _map_arrays(scenario: scenario_pb2.Scenario) -> tuple[list[np.ndarray], list[int], list[int]]:
    """Polylines, types and ids of every map feature with geometry, in proto order."""
    polylines, types, ids = [], [], []
    for feature in scenario.map_features:
        kind = feature.WhichOneof("feature_data")
        if kind == "lane":
            pts, ptype = _points(feature.lane.polyline), LANE_TYPES.get(feature.lane.type)
        elif kind == "road_line":
            pts, ptype = _points(feature.road_line.polyline), ROAD_LINE_TYPES.get(feature.road_line.type)
        elif kind == "road_edge":
            pts, ptype = _points(feature.road_edge.polyline), ROAD_EDGE_TYPES.get(feature.road_edge.type)
        elif kind == "stop_sign":
            p = feature.stop_sign.position
            pts, ptype = np.array([[p.x, p.y, p.z]], np.float64), PolylineType.STOP_SIGN
        elif kind in POLYGON_TYPES:
            pts, ptype = _closed(_points(getattr(feature, kind).polygon)), POLYGON_TYPES[kind]
        else:  # a feature kind newer than our protos, or none set
            continue
        if ptype is None:  # an enum value newer than our tables: keep the geometry, type unknown
            ptype = PolylineType.LANE_UNDEFINED if kind == "lane" else PolylineType.ROAD_LINE_UNKNOWN
        if len(pts) == 0:  # no geometry: nothing for the sample builder to use
            continue
        polylines.append(pts)
        types.append(int(ptype))
        ids.append(int(feature.id))
    return polylines, types, ids


def _signals(scenario: scenario_pb2.Scenario, T: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Traffic lights: (lane ids [S] sorted, states [T, S] int8 `SignalState`, stop points [S, 3]).

    A signal is every controlled lane that appears in any frame; a frame where it is absent reads
    UNKNOWN (WOMD's own "no information"). The stop point is the last one given for that lane.
    """
    entries = []  # (frame, lane, state)
    stop: dict[int, tuple[float, float, float]] = {}
    for t, dyn in enumerate(scenario.dynamic_map_states[:T]):
        for ls in dyn.lane_states:
            entries.append((t, int(ls.lane), int(ls.state)))
            stop[int(ls.lane)] = (ls.stop_point.x, ls.stop_point.y, ls.stop_point.z)
    lane_ids = np.array(sorted(stop), np.int64)
    states = np.zeros((T, len(lane_ids)), np.int8)
    if entries:
        e = np.asarray(entries, np.int64)
        states[e[:, 0], np.searchsorted(lane_ids, e[:, 1])] = e[:, 2]
    points = np.array([stop[int(lane)] for lane in lane_ids], np.float32).reshape(-1, 3)
    return lane_ids, states, points


def scene_from_womd_proto(scenario: scenario_pb2.Scenario) -> Scene:
    """Convert one WOMD `Scenario` proto to a validated `Scene`.

    Track ids are the WOMD ids as strings; invalid frames hold zeros (WOMD writes -1 there).
    Roles: tracks_to_predict -> SCORED, all others (the SDC included) UNSCORED.
    Raises `SceneError` if the proto is not a usable Scenario.
    """
    T = len(scenario.timestamps_seconds)
    if T == 0 or not scenario.scenario_id:
        raise SceneError("not a Scenario proto: no scenario_id or no timestamps")
    A = len(scenario.tracks)
    sid = scenario.scenario_id
    states = np.zeros((A, T, 10), np.float64)
    for i, track in enumerate(scenario.tracks):
        if len(track.states) != T:
            raise SceneError(f"scene {sid!r} (womd): track {track.id}: {len(track.states)} states "
                             f"for {T} timestamps")
        states[i] = [(s.center_x, s.center_y, s.center_z, s.length, s.width, s.height, s.heading,
                      s.velocity_x, s.velocity_y, s.valid) for s in track.states]
    valid = states[..., 9] > 0.5
    states[~valid] = 0.0  # WOMD fills invalid states with -1; ours are zeros
    track_ids = np.array([str(t.id) for t in scenario.tracks], dtype=str).reshape(A)
    object_type = np.array([t.object_type for t in scenario.tracks], np.int64).reshape(A)
    object_type[(object_type < 0) | (object_type > ObjectType.OTHER)] = ObjectType.OTHER  # newer enum values
    object_type = object_type.astype(np.int8)

    to_predict = np.zeros(A, bool)
    for req in scenario.tracks_to_predict:
        if not 0 <= req.track_index < A:
            raise SceneError(f"scene {sid!r} (womd): tracks_to_predict index {req.track_index} "
                             f"outside {A} tracks")
        to_predict[req.track_index] = True
    is_sdc = np.zeros(A, bool)
    if 0 <= scenario.sdc_track_index < A:
        is_sdc[scenario.sdc_track_index] = True
    role = np.where(to_predict, TrackRole.SCORED, TrackRole.UNSCORED).astype(np.int8)
    interest = np.isin(np.array([t.id for t in scenario.tracks], np.int64),
                       np.array(scenario.objects_of_interest, np.int64))

    polylines, types, ids = _map_arrays(scenario)
    offsets = np.zeros(len(polylines) + 1, np.int64)
    offsets[1:] = np.cumsum([len(p) for p in polylines])
    map_points = (np.concatenate(polylines, 0) if polylines else np.zeros((0, 3))).astype(np.float32)
    sig_lanes, sig_states, sig_points = _signals(scenario, T)

    return Scene(
        scenario_id=sid,
        source="womd",
        timestamps=np.asarray(scenario.timestamps_seconds, np.float64),
        current_index=int(scenario.current_time_index),
        track_ids=track_ids,
        object_type=object_type,
        role=role,
        is_sdc=is_sdc,
        to_predict=to_predict,
        positions=states[..., 0:3].astype(np.float32),
        headings=states[..., 6].astype(np.float32),
        velocities=states[..., 7:9].astype(np.float32),
        sizes=states[..., 3:6].astype(np.float32),
        valid=valid,
        map_points=map_points,
        map_offsets=offsets,
        map_types=np.asarray(types, np.int8),
        map_ids=np.asarray(ids, np.int64),
        signal_lane_ids=sig_lanes,
        signal_states=sig_states,
        signal_points=sig_points,
        objects_of_interest=interest,
        meta={},
    ).validate()


def _tfrecord_files(spec: str | os.PathLike) -> list[str]:
    """A file, a directory (its files named *tfrecord*) or a glob -> sorted list of files."""
    spec = str(spec)
    if os.path.isfile(spec):
        return [spec]
    if os.path.isdir(spec):
        files = sorted(os.path.join(spec, n) for n in os.listdir(spec)
                       if "tfrecord" in n and os.path.isfile(os.path.join(spec, n)))
        if not files:
            raise FileNotFoundError(f"no TFRecord files (names containing 'tfrecord') in directory {spec}")
        return files
    files = sorted(p for p in glob.glob(spec) if os.path.isfile(p))
    if not files:
        raise FileNotFoundError(f"no TFRecord file, directory or glob match: {spec}")
    return files


class WomdSource(SceneSource):
    """WOMD TFRecords (a file, a directory or a glob); one work item per record, "path#offset"."""

    name = "womd"
    items_per_shard = 64

    def __init__(self, input: str | os.PathLike):
        self.input = str(input)

    def work_items(self) -> list[str]:
        """Files sorted by path; within a file, records in byte order. A file with a bad or truncated
        header ends with that record's offset (reading it yields the Failure that says why)."""
        items = []
        for path in _tfrecord_files(self.input):
            items.extend(f"{path}#{offset}" for offset in index_records(path))
        return items

    def read(self, item: str) -> Iterator[Scene | Failure]:
        path, _, off = item.rpartition("#")
        try:
            offset = int(off)
        except ValueError:
            yield Failure(item, "", f"bad work item {item!r}: expected 'path#<byte offset>'")
            return
        record = str(offset)
        try:
            payload = read_record_at(path, offset)
        except RecordError as e:
            yield Failure(path, record, e.reason)
            return
        except OSError as e:
            yield Failure(path, record, f"cannot read file: {e}")
            return
        scenario = scenario_pb2.Scenario()
        try:
            scenario.ParseFromString(payload)
        except DecodeError as e:
            yield Failure(path, record, f"not a Scenario proto: {e}")
            return
        try:
            yield scene_from_womd_proto(scenario)
        except SceneError as e:
            yield Failure(path, record, str(e))
        except Exception as e:  # never raise out of read: name what went wrong
            yield Failure(path, record, f"{type(e).__name__}: {e}")
