"""Waymo Open Motion Dataset reader: TFRecords of `waymo.open_dataset.Scenario` protos -> `Scene`.

Records are framed by our own reader (`data_prep.tfrecord`), which checks both CRC32C checksums of
every record; only the protos of `waymo_open_dataset` are used (they need `protobuf`, not TensorFlow).

Work items are single records, "path#<byte offset>", found by scanning the framing of each file.

Speed: `scene_from_womd_bytes` decodes the hot repeated fields (`Track.states`, the polylines /
polygons of map features: ~7,500 `ObjectState` and ~20,000 `MapPoint` messages per scenario) straight
from the wire format with numpy (`data_prep.womd_wire`): ~3-4x faster per scenario than reading them
message by message (what is left is mostly the rest of the conversion). Whenever the bytes are not in
a layout it knows, it uses the per-message reference path (`data_prep.womd_proto`,
`scene_from_womd_proto_reference`), which the tests (tests/test_readers_speed_equivalence.py) check
it against, bit for bit. Both paths end in the same conversion (`_convert`).
"""

from __future__ import annotations

import functools
import glob
import os
from collections.abc import Iterator

import numpy as np
from google.protobuf.message import DecodeError
from waymo_open_dataset.protos import scenario_pb2

from data_prep.protowire import WireUnsupported
from data_prep.source import Failure, SceneSource
from data_prep.tfrecord import RecordError, index_records, next_valid_record, read_record_at
from data_prep.womd_proto import reference_map, reference_states, signals, signals_reference
from data_prep.womd_wire import decode_hot, fast_scenario_class
from unitraj_awta.scene import ObjectType, Scene, SceneError, TrackRole

#: WOMD's official current frame (1.1 s of history at 10 Hz); the proto carries it too.
WOMD_CURRENT_INDEX = 10


def scene_from_womd_bytes(payload: bytes) -> Scene:
    """Convert one serialized WOMD `Scenario` to a validated `Scene` (see `scene_from_womd_proto`).

    Decodes the hot fields from the wire format; falls back to the per-message reference path for any
    layout the fast path does not handle. Raises `DecodeError` (not a parsable Scenario) or `SceneError`.
    """
    try:
        fast = fast_scenario_class().FromString(payload)
        states, map_arrays = decode_hot(payload, fast)
    except (DecodeError, WireUnsupported, IndexError):
        scenario = scenario_pb2.Scenario()
        scenario.ParseFromString(payload)
        return scene_from_womd_proto_reference(scenario)
    return _convert(fast, lambda A, T: states.reshape(A, T, 10), lambda _: map_arrays, signals)


def scene_from_womd_proto(scenario: scenario_pb2.Scenario) -> Scene:
    """Convert one WOMD `Scenario` proto to a validated `Scene`.

    Track ids are the WOMD ids as strings; invalid frames hold zeros (WOMD writes -1 there).
    Roles: tracks_to_predict -> SCORED, all others (the SDC included) UNSCORED.
    Raises `SceneError` if the proto is not a usable Scenario.
    (Serializes it for `scene_from_womd_bytes`: still ~3x faster than reading it message by message.)
    """
    return scene_from_womd_bytes(scenario.SerializeToString())


def scene_from_womd_proto_reference(scenario: scenario_pb2.Scenario) -> Scene:
    """`scene_from_womd_proto` reading every state and map point message by message (`womd_proto`: the
    reference the fast path is tested against, and its fallback)."""
    return _convert(scenario, functools.partial(reference_states, scenario), reference_map, signals_reference)


def _convert(scenario, read_states, read_map, read_signals) -> Scene:
    """The conversion of both paths: `read_states(A, T)` -> [A, T, 10] float64 state rows,
    `read_map(scenario)` as `womd_proto.reference_map`, `read_signals` as `womd_proto.signals`."""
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
        **read_map(scenario),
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
