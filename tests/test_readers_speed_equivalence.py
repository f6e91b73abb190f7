"""The readers' fast paths give exactly (bit for bit) the `Scene` of their per-message reference paths.

WOMD: the wire-format decoder (`data_prep.womd_wire`) against `scene_from_womd_proto_reference`, on
the real sample scenario and on exported synthetic scenes, also with fields omitted (what proto3
writers do with zeros), explicit zeros, fields out of order or repeated, merged messages, and on
layouts the fast path hands to the reference (which must then still give the same scene).
No timings here: speed is measured outside the tests.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from google.protobuf.message import DecodeError
from waymo_open_dataset.protos import map_pb2, scenario_pb2

from data_prep import womd, womd_proto, womd_wire
from data_prep.protowire import WireUnsupported
from data_prep.synthetic import generate_scene
from data_prep.tfrecord import read_record_at
from data_prep.writers import scene_to_womd_proto, write_womd_tfrecord
from unitraj_awta.scene import Scene

SAMPLE = "/work/shared/data/womd/motion_data_one_scenario.tfrecord"
STATE_FIELDS = womd_proto.STATE_FIELDS


def assert_same_scene(a: Scene, b: Scene) -> None:
    """Every field equal; arrays of the same dtype and shape with the same bytes (-0.0 is not 0.0)."""
    for f in dataclasses.fields(Scene):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert isinstance(x, np.ndarray) and isinstance(y, np.ndarray), f.name
            assert x.dtype == y.dtype and x.shape == y.shape, (f.name, x.dtype, y.dtype, x.shape, y.shape)
            if x.dtype.kind in "fc":
                assert np.array_equal(x.view(np.uint8), y.view(np.uint8)), f.name
            else:
                np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


def reference(payload: bytes) -> Scene:
    return womd.scene_from_womd_proto_reference(scenario_pb2.Scenario.FromString(payload))


def check_fast(payload: bytes) -> Scene:
    """The fast path handles `payload` itself (no fallback) and agrees with the reference."""
    womd_wire.decode_hot(payload, womd_wire.fast_scenario_class().FromString(payload))  # raises if it would fall back
    scene = womd.scene_from_womd_bytes(payload)
    assert_same_scene(scene, reference(payload))
    return scene


def check_fallback(payload: bytes) -> Scene:
    """The fast path hands `payload` to the reference path, and the result is the reference's."""
    with pytest.raises(WireUnsupported):
        womd_wire.decode_hot(payload, womd_wire.fast_scenario_class().FromString(payload))
    scene = womd.scene_from_womd_bytes(payload)
    assert_same_scene(scene, reference(payload))
    return scene


def synthetic_protos(n: int = 6, seed: int = 3) -> list[scenario_pb2.Scenario]:
    return [scene_to_womd_proto(generate_scene(np.random.default_rng([seed, i]), i, dense=True, seed=seed))
            for i in range(n)]


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        out.append((n & 0x7F) | (0x80 if n > 0x7F else 0))
        n >>= 7
        if not n:
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited field."""
    return _varint((number << 3) | 2) + _varint(len(payload)) + payload


# --------------------------------------------------------------------------------------------- WOMD

def test_womd_real_sample():
    payload = read_record_at(SAMPLE, 0)
    scene = check_fast(payload)
    assert scene.num_tracks == 83 and scene.num_polylines == 301
    assert 0 < scene.valid.sum() < scene.valid.size  # invalid states (WOMD writes them with valid=false)
    (got,) = list(womd.WomdSource(SAMPLE).read(f"{SAMPLE}#0"))
    assert_same_scene(got, scene)


def test_womd_synthetic_scenes_through_a_tfrecord(tmp_path):
    scenes = [generate_scene(np.random.default_rng([5, i]), i, dense=True, seed=5) for i in range(6)]
    path = tmp_path / "synthetic.tfrecord"
    offsets = write_womd_tfrecord(path, scenes)
    source = womd.WomdSource(path)
    for offset in offsets:
        payload = read_record_at(path, offset)
        scene = check_fast(payload)
        assert (~scene.valid).any() and scene.num_polylines > 100
        (got,) = list(source.read(f"{path}#{offset}"))
        assert_same_scene(got, scene)


def test_womd_omitted_and_zero_fields():
    """proto3-style writers omit zero values: absent fields read 0 (or False); explicit zeros and
    -0.0 stay what they are; each state and point has its own subset of fields."""
    rng = np.random.default_rng(11)
    for k, sc in enumerate(synthetic_protos(5, seed=11)):
        for track in sc.tracks:
            for s in track.states:
                r = rng.random()
                if r < 0.3:  # drop a random subset of fields
                    for name in STATE_FIELDS:
                        if rng.random() < 0.4:
                            s.ClearField(name)
                elif r < 0.45:  # explicit zeros (present on the wire) and negative zeros
                    for name in STATE_FIELDS[:9]:
                        if rng.random() < 0.5:
                            setattr(s, name, -0.0 if rng.random() < 0.3 else 0.0)
                elif r < 0.5:
                    s.valid = False
        for feature in sc.map_features:
            kind = feature.WhichOneof("feature_data")
            if kind not in womd_proto.GEOMETRY_FIELDS:
                continue
            points = getattr(getattr(feature, kind), womd_proto.GEOMETRY_FIELDS[kind])
            mode = (k + feature.id) % 4  # whole features without z (a 2D map), mixed, untouched
            for p in points:
                if mode == 0 or (mode == 1 and rng.random() < 0.5):
                    p.ClearField("z")
                if mode == 1 and rng.random() < 0.2:
                    p.x = 0.0
                if mode == 2 and rng.random() < 0.1:
                    p.ClearField("y")
        payload = sc.SerializeToString()
        scene = check_fast(payload)
        assert scene.valid.any()


def test_womd_states_out_of_order_repeated_and_long():
    """Hand-encoded states: fields in reverse order, a field twice (the last one wins), a state made
    of three merged encodings (longer than 127 bytes: a two-byte length), an empty state."""
    sc = synthetic_protos(1, seed=21)[0]
    fast = womd_wire.fast_scenario_class().FromString(sc.SerializeToString())
    State = scenario_pb2.ObjectState
    reverse = b"".join(State(**{name: float(i + 1) if name != "valid" else True}).SerializeToString()
                       for i, name in reversed(list(enumerate(STATE_FIELDS))))
    twice = State(center_x=1.0, valid=True).SerializeToString() + State(center_x=7.5, heading=0.25).SerializeToString()
    full = State(center_x=1, center_y=2, center_z=3, length=4, width=5, height=6, heading=0.5, velocity_x=-1,
             velocity_y=-2, valid=True).SerializeToString()
    long = full + State(center_y=9.0, width=1.5).SerializeToString() + full
    assert len(long) > 127
    bool_varint = State(center_x=3.0).SerializeToString() + b"\x58\x82\x00"  # valid as a 2-byte varint (2)
    for t, raw in enumerate([reverse, twice, long, b"", bool_varint] * 3):
        fast.tracks[t % len(fast.tracks)].states[10 + t] = raw
    payload = fast.SerializeToString()
    scene = check_fast(payload)
    assert scene.valid[1, 11] and scene.positions[1, 11, 0] == 7.5


def test_womd_merged_map_feature():
    """A map feature whose lane appears twice on the wire: the two lanes merge (their polylines
    concatenate). The fast path must find both parts."""
    sc = synthetic_protos(1, seed=31)[0]
    lane1 = map_pb2.LaneCenter(type=2, polyline=[map_pb2.MapPoint(x=1, y=2, z=3), map_pb2.MapPoint(x=4, y=5)])
    lane2 = map_pb2.LaneCenter(speed_limit_mph=25, polyline=[map_pb2.MapPoint(x=6, y=7, z=8)], entry_lanes=[1, 2])
    feature = (map_pb2.MapFeature(id=987654).SerializeToString() + _field(3, lane1.SerializeToString())
               + _field(3, lane2.SerializeToString()))
    payload = sc.SerializeToString() + _field(womd_wire._FEATURES_NO, feature)
    scene = check_fast(payload)
    i = int(np.flatnonzero(scene.map_ids == 987654)[0])
    np.testing.assert_array_equal(scene.polyline(i), np.array([[1, 2, 3], [4, 5, 0], [6, 7, 8]], np.float32))


@pytest.mark.parametrize("case", ["oneof_switch", "unknown_state_field", "state_field_wrong_wire_type"])
def test_womd_layouts_left_to_the_reference(case):
    sc = synthetic_protos(1, seed=41)[0]
    payload = sc.SerializeToString()
    if case == "oneof_switch":  # a lane, then a road line in the same feature: only the road line counts
        lane = map_pb2.LaneCenter(polyline=[map_pb2.MapPoint(x=1, y=2, z=3)])
        line = map_pb2.RoadLine(type=1, polyline=[map_pb2.MapPoint(x=5, y=5, z=5)] * 2)
        feature = (map_pb2.MapFeature(id=55555).SerializeToString() + _field(3, lane.SerializeToString())
                   + _field(4, line.SerializeToString()))
        payload += _field(womd_wire._FEATURES_NO, feature)
    else:
        fast = womd_wire.fast_scenario_class().FromString(payload)
        extra = _field(15, b"xyz") if case == "unknown_state_field" else b"\x10\x05"  # center_x as a varint
        fast.tracks[2].states[4] = bytes(fast.tracks[2].states[4]) + extra
        payload = fast.SerializeToString()
    scene = check_fallback(payload)
    if case == "oneof_switch":
        i = int(np.flatnonzero(scene.map_ids == 55555)[0])
        np.testing.assert_array_equal(scene.polyline(i), np.full((2, 3), 5, np.float32))


def test_womd_malformed_state_is_a_decode_error_as_before():
    sc = synthetic_protos(1, seed=51)[0]
    fast = womd_wire.fast_scenario_class().FromString(sc.SerializeToString())
    fast.tracks[0].states[3] = bytes(fast.tracks[0].states[3])[:-3]  # a value cut short
    payload = fast.SerializeToString()
    with pytest.raises(WireUnsupported):
        womd_wire.decode_hot(payload, womd_wire.fast_scenario_class().FromString(payload))
    with pytest.raises(DecodeError):
        scenario_pb2.Scenario.FromString(payload)
    with pytest.raises(DecodeError):
        womd.scene_from_womd_bytes(payload)


def test_womd_many_layouts_in_one_group():
    """More distinct layouts of one entry length than the decoder vectorises (entry-by-entry path)."""
    sc = synthetic_protos(1, seed=61)[0]
    fast = womd_wire.fast_scenario_class().FromString(sc.SerializeToString())
    State = scenario_pb2.ObjectState
    names = STATE_FIELDS[3:9]  # six 5-byte float fields: states with three of them all have 15 bytes
    k = 0
    for a in range(6):
        for b in range(a + 1, 6):
            for c in range(b + 1, 6):
                order = [names[a], names[b], names[c]][::(-1) ** k]
                raw = b"".join(State(**{n: 0.5 + k}).SerializeToString() for n in order)
                fast.tracks[k % 7].states[k] = raw
                k += 1
    assert k == 20
    check_fast(fast.SerializeToString())


# ---------------------------------------------------------------------------------------------- AV2

AV2_SID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
AV2_DIR = Path("/work/shared/data/av2") / AV2_SID


def _av2_both(directory: Path) -> Scene:
    """The batched centerlines give exactly the per-lane `compute_midpoint_line` scene."""
    from data_prep import av2

    parquet, map_json = av2._scenario_files(directory)
    fast = av2.scene_from_av2(parquet, map_json)
    assert_same_scene(fast, av2._scene_from_av2(parquet, map_json, av2._centerlines_reference))
    return fast


def test_av2_real_sample():
    scene = _av2_both(AV2_DIR)
    assert scene.num_polylines > 200


def test_av2_synthetic_scenes(tmp_path):
    from data_prep.writers import write_av2_scenario

    for i in range(5):
        scene = generate_scene(np.random.default_rng([9, i]), i, dense=True, seed=9)
        got = _av2_both(write_av2_scenario(scene, tmp_path))
        assert got.num_polylines > 10


def test_av2_centerlines_bit_for_bit_on_hard_boundaries():
    """Boundaries of 1 to 300 points (numpy sums of 8+ and 128+ terms are pairwise), repeated points
    (zero-length segments), single points (av2's pivot case), different lengths left and right, and
    degenerate ones (all points equal, infinite coordinates: av2 returns NaNs)."""
    from data_prep import av2

    rng = np.random.default_rng(0)
    lefts, rights = [], []
    for n in list(range(1, 40)) + [63, 64, 65, 127, 128, 129, 130, 200, 257, 300]:
        for _ in range(3):
            left = np.cumsum(rng.normal(0, 3, (n, 3)), axis=0) + rng.normal(0, 1000, 3)
            right = left + rng.normal(0, 2, 3)
            if n > 3 and rng.random() < 0.5:
                left[n // 2] = left[n // 2 - 1]  # a zero-length segment
            lefts.append(left)
            rights.append(right[: max(1, n - int(rng.integers(0, 3)))])
    lefts += [np.zeros((4, 3)), np.full((3, 3), 1e308) * [[1], [-1], [1]], np.ones((5, 3))]
    rights += [np.ones((4, 3)), np.zeros((3, 3)), np.ones((2, 3))]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        got = av2._centerlines(lefts, rights)
        want = av2._centerlines_reference(lefts, rights)
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g.dtype == w.dtype and g.shape == w.shape
        assert np.array_equal(g.view(np.uint8), w.view(np.uint8))
