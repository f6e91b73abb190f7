"""The fast WOMD path: a `Scenario`'s hot repeated fields decoded straight from its wire format.

The record is parsed with a copy of the `Scenario` type whose hot repeated fields (`Track.states`,
the polylines / polygons of map features) are raw bytes (`fast_scenario_class`); `decode_hot` decodes
those (~7,500 `ObjectState` and ~20,000 `MapPoint` messages per scenario) with numpy
(`data_prep.protowire`), in stages: locate the tracks and map features, decode the states, plan the
map (which features keep which points, their types as `womd_proto.feature_type` gives them), decode
the points, assemble the map arrays as `womd_proto.reference_map` returns them. Any layout it does not
know raises `WireUnsupported`, and `data_prep.womd` then reads the record message by message.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from google.protobuf.descriptor import FieldDescriptor
from waymo_open_dataset.protos import map_pb2, scenario_pb2

from data_prep.protowire import (
    LEN,
    VARINT,
    VARINT_PATTERN,
    EntryRuns,
    WireUnsupported,
    collect_entries,
    fast_message_class,
    field_spans,
    read_varint,
    scalar_prefix_pattern,
)
from data_prep.protowire_decode import FixedFieldsDecoder
from data_prep.womd_proto import GEOMETRY_FIELDS, POLYGON_TYPES, STATE_FIELDS, feature_type

_SCENARIO = scenario_pb2.Scenario.DESCRIPTOR
_TRACK = scenario_pb2.Track.DESCRIPTOR
_FEATURE = map_pb2.MapFeature.DESCRIPTOR
_HOT_FIELDS = {(_TRACK.full_name, "states")} | {
    (_FEATURE.fields_by_name[member].message_type.full_name, name) for member, name in GEOMETRY_FIELDS.items()}
_KINDS = {FieldDescriptor.TYPE_DOUBLE: "double", FieldDescriptor.TYPE_FLOAT: "float",
          FieldDescriptor.TYPE_BOOL: "bool"}


def _decoder(descriptor, names) -> FixedFieldsDecoder:
    fields = [descriptor.fields_by_name[n] for n in names]
    return FixedFieldsDecoder({f.number: (_KINDS[f.type], col) for col, f in enumerate(fields)},
                              [float(f.default_value) for f in fields])


_STATE_DECODER = _decoder(scenario_pb2.ObjectState.DESCRIPTOR, STATE_FIELDS)
_POINT_DECODER = _decoder(map_pb2.MapPoint.DESCRIPTOR, ("x", "y", "z"))
_TRACKS_NO = _SCENARIO.fields_by_name["tracks"].number
_FEATURES_NO = _SCENARIO.fields_by_name["map_features"].number
_STATES_NO = _TRACK.fields_by_name["states"].number
_MEMBER_NOS = frozenset(f.number for f in _FEATURE.oneofs_by_name["feature_data"].fields)
#: member -> (its field number in MapFeature, the field number of its points in the member)
_GEOMETRY_NOS = {member: (_FEATURE.fields_by_name[member].number,
                          _FEATURE.fields_by_name[member].message_type.fields_by_name[name].number)
                 for member, name in GEOMETRY_FIELDS.items()}
#: a MapPoint with x, y and z: three 9-byte fields
_POINT_BYTES = 27


def _canonical_feature(member: str) -> tuple[re.Pattern, int]:
    """(regex, points tag): a map feature as serializers write it, [id] member{[scalars] points...},
    up to where the member's points begin. Group 1: the member's length varint."""
    field_ = _FEATURE.fields_by_name[member]
    points_no = field_.message_type.fields_by_name[GEOMETRY_FIELDS[member]].number
    pattern = re.compile(
        b"(?:" + re.escape(bytes([(_FEATURE.fields_by_name["id"].number << 3) | VARINT])) + VARINT_PATTERN + b")?"
        + re.escape(bytes([(field_.number << 3) | LEN])) + b"(" + VARINT_PATTERN + b")"
        + scalar_prefix_pattern(field_.message_type, points_no), re.DOTALL)
    return pattern, (points_no << 3) | LEN


_CANONICAL_FEATURES = {member: _canonical_feature(member) for member in GEOMETRY_FIELDS}


@functools.cache
def fast_scenario_class():
    """`Scenario` with the hot repeated fields (`_HOT_FIELDS`) as `repeated bytes`."""
    return fast_message_class(_SCENARIO, _HOT_FIELDS)


class _PointRun(NamedTuple):
    """The points of one map feature: the feature is payload[start:end], its member `kind` has `count`
    points with field tag `tag`; `canonical`: where they begin if the feature is in the common layout
    ([id] member{[scalars] points}, checked by `_runs_ok`), else -1."""

    start: int
    end: int
    kind: str
    count: int
    tag: int
    canonical: int


@dataclass
class _MapPlan:
    """Per map feature with a type, in proto order: its point count (-k - 1: stop point k instead),
    whether it is a polygon, its type and id; the stop points; the runs of points to decode."""

    counts: list[int] = field(default_factory=list)
    polygon: list[bool] = field(default_factory=list)
    types: list[int] = field(default_factory=list)
    ids: list[int] = field(default_factory=list)
    stops: list[tuple[float, float, float]] = field(default_factory=list)
    runs: list[_PointRun] = field(default_factory=list)


def decode_hot(payload: bytes, fast) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The hot fields of `payload` (parsed as `fast`) from its bytes: (state rows [sum of all tracks'
    states, 10] float64 in track order, the map as `womd_proto.reference_map` returns it).
    Raises `WireUnsupported` where the reference path must decide."""
    track_spans, feature_spans = _top_level_spans(payload, fast)
    states = _decode_states(payload, track_spans, fast.tracks)
    plan = _plan_map(payload, feature_spans, fast.map_features)
    return states, _assemble_map(_decode_points(payload, plan.runs), plan)


def _top_level_spans(payload: bytes, fast) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Byte ranges of the tracks and of the map features, one per parsed message."""
    tracks, features = fast.tracks, fast.map_features
    spans = field_spans(payload, 0, len(payload), {_TRACKS_NO, _FEATURES_NO}, limit=len(tracks) + len(features))
    track_spans = [(a, b) for f, a, b in spans if f == _TRACKS_NO]
    feature_spans = [(a, b) for f, a, b in spans if f == _FEATURES_NO]
    if len(track_spans) != len(tracks) or len(feature_spans) != len(features):
        raise WireUnsupported("tracks or map features not where the parser found them")
    return track_spans, feature_spans


def _decode_states(payload: bytes, track_spans: list[tuple[int, int]], tracks) -> np.ndarray:
    """[sum of the tracks' states, 10] float64 state rows (`STATE_FIELDS`), in track order."""
    runs = EntryRuns()
    for span, track in zip(track_spans, tracks):
        collect_entries(payload, [span], _STATES_NO, len(track.states), runs)
    return _STATE_DECODER.decode(payload, runs)


def _plan_map(payload: bytes, feature_spans: list[tuple[int, int]], features) -> _MapPlan:
    """Which features the map keeps (those `womd_proto.map_arrays` keeps) and where their points are."""
    plan = _MapPlan()
    for (a, b), feature in zip(feature_spans, features):
        kind = feature.WhichOneof("feature_data")
        if kind is None:
            continue  # no member was ever set, so no points anywhere
        member = getattr(feature, kind)
        n = len(getattr(member, GEOMETRY_FIELDS[kind])) if kind in GEOMETRY_FIELDS else 0
        if n:
            plan.runs.append(_point_run(payload, a, b, kind, n))
        elif kind == "stop_sign" or kind in GEOMETRY_FIELDS:  # still: no other kind with points
            _check_one_kind(payload, a, b)
        ptype = feature_type(kind, member)
        if ptype is None:  # a feature kind newer than our protos
            continue
        if kind == "stop_sign":
            p = member.position
            plan.stops.append((p.x, p.y, p.z))
            n = -len(plan.stops)  # its one point is stops[-n - 1]
        plan.counts.append(n)  # also 0: dropped when the map is assembled
        plan.polygon.append(kind in POLYGON_TYPES)
        plan.types.append(int(ptype))
        plan.ids.append(int(feature.id))
    return plan


def _point_run(payload: bytes, a: int, b: int, kind: str, n: int) -> _PointRun:
    """The `n` points of the feature at payload[a:b], with where they start if its layout is the common
    one: [id] member{[scalars] n entries of 27-byte points} (the entries are checked by `_runs_ok`)."""
    pattern, tag = _CANONICAL_FEATURES[kind]
    m = pattern.match(payload, a, b)
    start = -1
    if m is not None:
        length, _ = read_varint(payload, m.start(1))
        if m.end(1) + length == b and m.end() + n * (_POINT_BYTES + 2) <= b:
            start = m.end()
    return _PointRun(a, b, kind, n, tag, start)


def _decode_points(payload: bytes, point_runs: list[_PointRun]) -> np.ndarray:
    """[P, 3] float64: the points of every run, in order. The canonical runs are checked all at once;
    the others are walked field by field."""
    ok = _runs_ok(payload, [r.canonical for r in point_runs], [r.count for r in point_runs],
                  [r.tag for r in point_runs])
    entries = EntryRuns()
    for run, good in zip(point_runs, ok):
        if good:
            entries.add(run.canonical + 2, _POINT_BYTES, run.count, 2)
            continue
        members = _check_one_kind(payload, run.start, run.end)
        member_no, points_no = _GEOMETRY_NOS[run.kind]
        if members[0][0] != member_no:
            raise WireUnsupported("map feature kind not where the parser found it")
        # repeated occurrences of the member merge: its points are those of all of them, in order
        collect_entries(payload, [(start, end) for _, start, end in members], points_no, run.count, entries)
    return _POINT_DECODER.decode(payload, entries)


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


def _assemble_map(points: np.ndarray, plan: _MapPlan) -> dict[str, np.ndarray]:
    """`womd_proto.reference_map`'s arrays from all decoded points [P, 3] (the features' points in
    order) and the plan's features and stop points."""
    counts = np.asarray(plan.counts, np.int64)
    is_stop = counts < 0
    n = np.where(is_stop, 1, counts)
    first = np.cumsum(np.where(is_stop, 0, counts)) - np.where(is_stop, 0, counts)
    first = np.where(is_stop, len(points) - counts - 1, first)  # stop points go after the decoded ones
    every = np.concatenate([points, np.asarray(plan.stops, np.float64).reshape(-1, 3)], 0)
    keep = n > 0  # features without geometry are dropped
    n, first = n[keep], first[keep]
    polygon = np.asarray(plan.polygon, bool)[keep]
    # WOMD polygons are implicitly closed: repeat the first point unless the last one equals it
    last = first + n - 1
    close = polygon & (n >= 2) & ~(every[first] == every[np.maximum(last, 0)]).all(axis=1)
    length = n + close
    offsets = np.zeros(len(length) + 1, np.int64)
    offsets[1:] = np.cumsum(length)
    rank = np.arange(offsets[-1]) - np.repeat(offsets[:-1], length)
    rank[rank >= np.repeat(n, length)] = 0  # the closing point is the first
    map_points = every[np.repeat(first, length) + rank].astype(np.float32)
    return {"map_points": map_points, "map_offsets": offsets,
            "map_types": np.asarray(plan.types, np.int8)[keep].reshape(-1),
            "map_ids": np.asarray(plan.ids, np.int64)[keep].reshape(-1)}
