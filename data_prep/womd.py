"""Waymo Open Motion Dataset reader: TFRecords of `waymo.open_dataset.Scenario` protos -> `Scene`.

Records are framed by our own reader (`data_prep.tfrecord`), which checks both CRC32C checksums of
every record; only the protos of `waymo_open_dataset` are used (they need `protobuf`, not TensorFlow).

Work items are single records, "path#<byte offset>", found by scanning the framing of each file.

Speed: `scene_from_womd_bytes` parses the record with a copy of the `Scenario` type whose hot repeated
fields (`Track.states`, the polylines / polygons of map features) are raw bytes, and decodes those
(~7,500 `ObjectState` and ~20,000 `MapPoint` messages per scenario) straight from the wire format
with numpy (`data_prep.protowire`): ~3-4x faster per scenario than reading them message by message
(what is left is mostly the rest of the conversion). Whenever the bytes are not in a layout it
knows, it uses the per-message reference path (`_scene_from_womd_proto_reference`), which the tests
(tests/test_readers_speed_equivalence.py) check it against, bit for bit.
"""

from __future__ import annotations

import functools
import glob
import os
import re
from collections.abc import Iterator

import numpy as np
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import DecodeError
from waymo_open_dataset.protos import map_pb2, scenario_pb2

from data_prep.protowire import (
    LEN,
    VARINT,
    VARINT_PATTERN,
    EntryRuns,
    FixedFieldsDecoder,
    WireUnsupported,
    collect_entries,
    fast_message_class,
    field_spans,
    read_varint,
    scalar_prefix_pattern,
)
from data_prep.source import Failure, SceneSource
from data_prep.tfrecord import RecordError, index_records, next_valid_record, read_record_at
from unitraj_awta.scene import ObjectType, PolylineType, Scene, SceneError, TrackRole, close_polygon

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
            pts, ptype = close_polygon(_points(getattr(feature, kind).polygon)), POLYGON_TYPES[kind]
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


def _signals(scenario, T: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`_signals_reference` with the stop point read once per lane (its last lane state), not per frame."""
    frames, lanes, states, last = [], [], [], {}
    for t, dyn in enumerate(scenario.dynamic_map_states[:T]):
        for ls in dyn.lane_states:
            lane = ls.lane
            frames.append(t)
            lanes.append(lane)
            states.append(ls.state)
            last[lane] = ls
    lane_ids = np.array(sorted(last), np.int64)
    out = np.zeros((T, len(lane_ids)), np.int8)
    if frames:
        out[np.asarray(frames, np.int64), np.searchsorted(lane_ids, np.asarray(lanes, np.int64))] = \
            np.asarray(states, np.int64)
    stops = [last[int(lane)].stop_point for lane in lane_ids]
    points = np.array([(p.x, p.y, p.z) for p in stops], np.float32).reshape(-1, 3)
    return lane_ids, out, points


def _signals_reference(scenario: scenario_pb2.Scenario, T: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


# ------------------------------------------------------------------------------ fast (wire) path

_SCENARIO = scenario_pb2.Scenario.DESCRIPTOR
_TRACK = scenario_pb2.Track.DESCRIPTOR
_FEATURE = map_pb2.MapFeature.DESCRIPTOR
#: the ObjectState fields in the column order of the [A, T, 10] state array
_STATE_FIELDS = ("center_x", "center_y", "center_z", "length", "width", "height", "heading",
                 "velocity_x", "velocity_y", "valid")
#: MapFeature oneof member -> the name of its repeated MapPoint field
_GEOMETRY_FIELDS = {"lane": "polyline", "road_line": "polyline", "road_edge": "polyline",
                    "crosswalk": "polygon", "speed_bump": "polygon", "driveway": "polygon"}
_HOT_FIELDS = {(_TRACK.full_name, "states")} | {
    (_FEATURE.fields_by_name[member].message_type.full_name, name) for member, name in _GEOMETRY_FIELDS.items()}
_KINDS = {FieldDescriptor.TYPE_DOUBLE: "double", FieldDescriptor.TYPE_FLOAT: "float",
          FieldDescriptor.TYPE_BOOL: "bool"}


def _decoder(descriptor, names) -> FixedFieldsDecoder:
    fields = [descriptor.fields_by_name[n] for n in names]
    return FixedFieldsDecoder({f.number: (_KINDS[f.type], col) for col, f in enumerate(fields)},
                              [float(f.default_value) for f in fields])


_STATE_DECODER = _decoder(scenario_pb2.ObjectState.DESCRIPTOR, _STATE_FIELDS)
_POINT_DECODER = _decoder(map_pb2.MapPoint.DESCRIPTOR, ("x", "y", "z"))
_TRACKS_NO = _SCENARIO.fields_by_name["tracks"].number
_FEATURES_NO = _SCENARIO.fields_by_name["map_features"].number
_STATES_NO = _TRACK.fields_by_name["states"].number
_MEMBER_NOS = frozenset(f.number for f in _FEATURE.oneofs_by_name["feature_data"].fields)
#: member -> (its field number in MapFeature, the field number of its points in the member)
_GEOMETRY_NOS = {member: (_FEATURE.fields_by_name[member].number,
                          _FEATURE.fields_by_name[member].message_type.fields_by_name[name].number)
                 for member, name in _GEOMETRY_FIELDS.items()}
#: a MapPoint with x, y and z: three 9-byte fields
_POINT_BYTES = 27


def _canonical_feature(member: str) -> tuple[re.Pattern, int]:
    """(regex, points tag): a map feature as serializers write it, [id] member{[scalars] points...},
    up to where the member's points begin. Group 1: the member's length varint."""
    field = _FEATURE.fields_by_name[member]
    points_no = field.message_type.fields_by_name[_GEOMETRY_FIELDS[member]].number
    pattern = re.compile(
        b"(?:" + re.escape(bytes([(_FEATURE.fields_by_name["id"].number << 3) | VARINT])) + VARINT_PATTERN + b")?"
        + re.escape(bytes([(field.number << 3) | LEN])) + b"(" + VARINT_PATTERN + b")"
        + scalar_prefix_pattern(field.message_type, points_no), re.DOTALL)
    return pattern, (points_no << 3) | LEN


_CANONICAL_FEATURES = {member: _canonical_feature(member) for member in _GEOMETRY_FIELDS}


@functools.cache
def _fast_scenario_class():
    """`Scenario` with the hot repeated fields (`_HOT_FIELDS`) as `repeated bytes`."""
    return fast_message_class(_SCENARIO, _HOT_FIELDS)


def _decode_hot(payload: bytes, fast) -> tuple[np.ndarray, tuple]:
    """The hot fields of `payload` (parsed as `fast`) from its bytes: (state rows [sum of all tracks'
    states, 10] float64 in track order, the map as `_reference_map` returns it).
    Raises `WireUnsupported` where the reference path must decide."""
    tracks, features = fast.tracks, fast.map_features
    spans = field_spans(payload, 0, len(payload), {_TRACKS_NO, _FEATURES_NO}, limit=len(tracks) + len(features))
    track_spans = [(a, b) for f, a, b in spans if f == _TRACKS_NO]
    feature_spans = [(a, b) for f, a, b in spans if f == _FEATURES_NO]
    if len(track_spans) != len(tracks) or len(feature_spans) != len(features):
        raise WireUnsupported("tracks or map features not where the parser found them")
    runs = EntryRuns()
    for span, track in zip(track_spans, tracks):
        collect_entries(payload, [span], _STATES_NO, len(track.states), runs)
    states = _STATE_DECODER.decode(payload, runs)

    counts, polygon, types, ids, stops = [], [], [], [], []  # per feature with geometry
    todo = []  # (feature span, kind, n, canonical run start or -1) of features with points
    for (a, b), feature in zip(feature_spans, features):
        kind = feature.WhichOneof("feature_data")
        if kind is None:
            continue  # no member was ever set, so no points anywhere
        member = getattr(feature, kind)
        n = len(getattr(member, _GEOMETRY_FIELDS[kind])) if kind in _GEOMETRY_FIELDS else 0
        if n:  # the common layout: [id] member{[scalars] n entries of 27-byte points}, checked below
            pattern, tag = _CANONICAL_FEATURES[kind]
            m = pattern.match(payload, a, b)
            start = -1
            if m is not None:
                length, _ = read_varint(payload, m.start(1))
                if m.end(1) + length == b and m.end() + n * (_POINT_BYTES + 2) <= b:
                    start = m.end()
            todo.append((a, b, kind, n, tag, start))
        elif kind == "stop_sign" or kind in _GEOMETRY_FIELDS:  # still: no other kind with points
            _check_one_kind(payload, a, b)
        # types and the kept features exactly as `_map_arrays`
        if kind == "lane":
            ptype = LANE_TYPES.get(member.type, PolylineType.LANE_UNDEFINED)
        elif kind == "road_line":
            ptype = ROAD_LINE_TYPES.get(member.type, PolylineType.ROAD_LINE_UNKNOWN)
        elif kind == "road_edge":
            ptype = ROAD_EDGE_TYPES.get(member.type, PolylineType.ROAD_LINE_UNKNOWN)
        elif kind == "stop_sign":
            p = member.position
            stops.append((p.x, p.y, p.z))
            counts.append(-len(stops))  # a stop sign: its one point is stops[-count - 1]
            polygon.append(False)
            types.append(int(PolylineType.STOP_SIGN))
            ids.append(int(feature.id))
            continue
        elif kind in POLYGON_TYPES:
            ptype = POLYGON_TYPES[kind]
        else:  # a feature kind newer than our protos
            continue
        counts.append(n)  # also 0: dropped below
        polygon.append(kind in POLYGON_TYPES)
        types.append(int(ptype))
        ids.append(int(feature.id))

    # the canonical runs at once: n entries of one-byte tag and length 27, one after the other
    ok = _runs_ok(payload, [t[5] for t in todo], [t[3] for t in todo], [t[4] for t in todo])
    runs = EntryRuns()
    for (a, b, kind, n, _, start), good in zip(todo, ok):
        if good:
            runs.add(start + 2, _POINT_BYTES, n, 2)
            continue
        members = _check_one_kind(payload, a, b)
        member_no, points_no = _GEOMETRY_NOS[kind]
        if members[0][0] != member_no:
            raise WireUnsupported("map feature kind not where the parser found it")
        # repeated occurrences of the member merge: its points are those of all of them, in order
        collect_entries(payload, [(start, end) for _, start, end in members], points_no, n, runs)
    points = _POINT_DECODER.decode(payload, runs)
    return states, _assemble_map(points, stops, counts, polygon, types, ids)


def _check_one_kind(payload: bytes, a: int, b: int) -> list[tuple[int, int, int]]:
    """The oneof member fields of the map feature at payload[a:b]; WireUnsupported if there are two
    kinds (the later one clears the earlier, whose points the fast path would not have checked)."""
    members = field_spans(payload, a, b, _MEMBER_NOS)
    if len(members) > 1 and any(f != members[0][0] for f, _, _ in members):
        raise WireUnsupported("map feature with more than one kind")
    return members


def _runs_ok(payload: bytes, starts: list[int], counts: list[int], tags: list[int]) -> np.ndarray:
    """[R] bool: whether run r has counts[r] entries `tags[r] 27 <27 bytes>` back to back from
    starts[r] (-1: no run). Then they are consecutive fields; the decoder checks their contents."""
    starts_ = np.asarray(starts, np.int64)
    counts_ = np.where(starts_ >= 0, np.asarray(counts, np.int64), 0)
    total = int(counts_.sum())
    if not total:
        return starts_ >= 0
    first = np.cumsum(counts_) - counts_
    at = np.repeat(starts_, counts_) + (np.arange(total) - np.repeat(first, counts_)) * (_POINT_BYTES + 2)
    buf = np.frombuffer(payload, np.uint8)
    good = (buf[at] == np.repeat(np.asarray(tags, np.uint8), counts_)) & (buf[at + 1] == _POINT_BYTES)
    bad = np.bincount(np.repeat(np.arange(len(starts_)), counts_)[~good], minlength=len(starts_))
    return (starts_ >= 0) & (bad == 0)


def _assemble_map(points, stops, counts, polygon, types, ids) -> tuple:
    """`_reference_map`'s arrays from all decoded points [P, 3] (the features' points in order),
    stop points, and per feature: count (-k-1: stop point k), is-polygon, type, id."""
    counts = np.asarray(counts, np.int64)
    is_stop = counts < 0
    n = np.where(is_stop, 1, counts)
    first = np.cumsum(np.where(is_stop, 0, counts)) - np.where(is_stop, 0, counts)
    first = np.where(is_stop, len(points) - counts - 1, first)  # stop points go after the decoded ones
    every = np.concatenate([points, np.asarray(stops, np.float64).reshape(-1, 3)], 0)
    keep = n > 0  # features without geometry are dropped
    n, first = n[keep], first[keep]
    polygon = np.asarray(polygon, bool)[keep]
    # WOMD polygons are implicitly closed: repeat the first point unless the last one equals it
    last = first + n - 1
    close = polygon & (n >= 2) & ~(every[first] == every[np.maximum(last, 0)]).all(axis=1)
    length = n + close
    offsets = np.zeros(len(length) + 1, np.int64)
    offsets[1:] = np.cumsum(length)
    rank = np.arange(offsets[-1]) - np.repeat(offsets[:-1], length)
    rank[rank >= np.repeat(n, length)] = 0  # the closing point is the first
    map_points = every[np.repeat(first, length) + rank].astype(np.float32)
    return (map_points, offsets, np.asarray(types, np.int8)[keep].reshape(-1),
            np.asarray(ids, np.int64)[keep].reshape(-1))


def scene_from_womd_bytes(payload: bytes) -> Scene:
    """Convert one serialized WOMD `Scenario` to a validated `Scene` (see `scene_from_womd_proto`).

    Decodes the hot fields from the wire format; falls back to the per-message reference path for any
    layout the fast path does not handle. Raises `DecodeError` (not a parsable Scenario) or `SceneError`.
    """
    try:
        fast = _fast_scenario_class().FromString(payload)
        states, map_arrays = _decode_hot(payload, fast)
    except (DecodeError, WireUnsupported, IndexError):
        scenario = scenario_pb2.Scenario()
        scenario.ParseFromString(payload)
        return _scene_from_womd_proto_reference(scenario)
    return _convert(fast, lambda A, T: states.reshape(A, T, 10), lambda _: map_arrays, _signals)


def scene_from_womd_proto(scenario: scenario_pb2.Scenario) -> Scene:
    """Convert one WOMD `Scenario` proto to a validated `Scene`.

    Track ids are the WOMD ids as strings; invalid frames hold zeros (WOMD writes -1 there).
    Roles: tracks_to_predict -> SCORED, all others (the SDC included) UNSCORED.
    Raises `SceneError` if the proto is not a usable Scenario.
    (Serializes it for `scene_from_womd_bytes`: still ~3x faster than reading it message by message.)
    """
    return scene_from_womd_bytes(scenario.SerializeToString())


def _reference_states(scenario: scenario_pb2.Scenario, A: int, T: int) -> np.ndarray:
    """[A, T, 10] float64 state rows read message by message."""
    states = np.zeros((A, T, 10), np.float64)
    for i, track in enumerate(scenario.tracks):
        states[i] = [(s.center_x, s.center_y, s.center_z, s.length, s.width, s.height, s.heading,
                      s.velocity_x, s.velocity_y, s.valid) for s in track.states]
    return states


def _scene_from_womd_proto_reference(scenario: scenario_pb2.Scenario) -> Scene:
    """`scene_from_womd_proto` reading every state and map point message by message (the reference
    the fast path is tested against, and its fallback)."""
    return _convert(scenario, functools.partial(_reference_states, scenario), _reference_map, _signals_reference)


def _reference_map(scenario: scenario_pb2.Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(map_points [P, 3] float32, map_offsets, map_types int8, map_ids int64), message by message."""
    polylines, types, ids = _map_arrays(scenario)
    offsets = np.zeros(len(polylines) + 1, np.int64)
    offsets[1:] = np.cumsum([len(p) for p in polylines])
    map_points = (np.concatenate(polylines, 0) if polylines else np.zeros((0, 3))).astype(np.float32)
    return map_points, offsets, np.asarray(types, np.int8), np.asarray(ids, np.int64)


def _convert(scenario, read_states, read_map, read_signals) -> Scene:
    """The conversion of both paths: `read_states(A, T)` -> [A, T, 10] float64 state rows,
    `read_map(scenario)` as `_reference_map`, `read_signals` as `_signals`."""
    T = len(scenario.timestamps_seconds)
    if T == 0 or not scenario.scenario_id:
        raise SceneError("not a Scenario proto: no scenario_id or no timestamps")
    A = len(scenario.tracks)
    sid = scenario.scenario_id
    for track in scenario.tracks:
        if len(track.states) != T:
            raise SceneError(f"scene {sid!r} (womd): track {track.id}: {len(track.states)} states "
                             f"for {T} timestamps")
    states = read_states(A, T)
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

    map_points, offsets, types, ids = read_map(scenario)
    sig_lanes, sig_states, sig_points = read_signals(scenario, T)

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
        map_types=types,
        map_ids=ids,
        signal_lane_ids=sig_lanes,
        signal_states=sig_states,
        signal_points=sig_points,
        objects_of_interest=interest,
        meta={},
    ).validate()


def _tfrecord_files(spec: str | os.PathLike) -> list[str]:
    """A file, a directory (its files named *tfrecord*) or a glob -> sorted list of files."""
    spec = os.path.expanduser(str(spec))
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


def _skipped(path: str, offset: int, reason: str) -> str:
    """For a record whose header is bad: how many bytes the reader skips to resynchronise."""
    if "CRC mismatch in payload" in reason:
        return ""  # the header was right: the next record is where it says
    size = os.path.getsize(path)
    resume = next_valid_record(path, offset + 1)
    if resume is None:
        return f"; skipped the last {size - offset} bytes of the file (no valid record after it)"
    return f"; skipped {resume - offset} bytes to the next valid record at byte {resume}"


class WomdSource(SceneSource):
    """WOMD TFRecords (a file, a directory or a glob); one work item per record, "path#offset"."""

    name = "womd"
    items_per_shard = 64

    def __init__(self, input: str | os.PathLike):
        self.input = os.path.expanduser(str(input))

    def settings(self) -> dict:
        return {"input": os.path.abspath(self.input)}

    def work_items(self) -> list[str]:
        """Files sorted by path; within a file, records in byte order. A record with a bad or truncated
        header is listed too (reading it yields the Failure that says why and how many bytes were
        skipped); the scan resynchronises on the next whole record after it. An empty file is one
        item, "path#0", whose Failure names it."""
        items = []
        for path in _tfrecord_files(self.input):
            offsets = index_records(path)
            items.extend(f"{path}#{offset}" for offset in (offsets or [0]))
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
            if offset == 0 and os.path.getsize(path) == 0:
                yield Failure(path, record, "empty TFRecord file (0 bytes): no record to read")
                return
            payload = read_record_at(path, offset)
        except RecordError as e:
            yield Failure(path, record, e.reason + _skipped(path, offset, e.reason))
            return
        except OSError as e:
            yield Failure(path, record, f"cannot read file: {e}")
            return
        yield self.guarded(path, record, lambda: scene_from_womd_bytes(payload),
                           prefixes=((DecodeError, "not a Scenario proto: "),))
