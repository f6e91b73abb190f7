"""WOMD reader: the real sample scenario, and bad records as named Failures."""

from __future__ import annotations

import shutil
import struct
from collections import Counter

import numpy as np
import pytest
from waymo_open_dataset.protos import scenario_pb2

from data_prep.source import Failure
from data_prep.tfrecord import index_records, read_record_at, write_records
from data_prep.womd import WomdSource, scene_from_womd_proto
from data_prep.writers import scene_to_womd_proto
from tests.helpers.known_scenes import hand_made_scene
from unitraj_awta.scene import ObjectType, PolylineType, Scene, SignalState, TrackRole

SAMPLE = "/work/shared/data/womd/motion_data_one_scenario.tfrecord"
P = PolylineType


@pytest.fixture(scope="module")
def sample_scene() -> Scene:
    source = WomdSource(SAMPLE)
    items = source.work_items()
    assert items == [f"{SAMPLE}#0"]
    (scene,) = list(source.read(items[0]))
    assert isinstance(scene, Scene), scene
    return scene


def test_sample_tracks(sample_scene):
    s = sample_scene
    assert s.scenario_id == "637f20cafde22ff8" and s.source == "womd"
    assert (s.num_tracks, s.num_frames, s.current_index) == (83, 91, 10)
    np.testing.assert_allclose(np.diff(s.timestamps), 0.1, atol=1e-3)
    assert s.timestamps[0] == 0.0
    assert s.track_ids[s.to_predict].tolist() == ["1675", "1676", "2320"]
    assert (s.role[s.to_predict] == TrackRole.SCORED).all() and (s.role[~s.to_predict] == TrackRole.UNSCORED).all()
    assert s.is_sdc.sum() == 1 and int(np.flatnonzero(s.is_sdc)[0]) == 82 and s.track_ids[82] == "2406"
    assert Counter(s.object_type.tolist()) == {ObjectType.VEHICLE: 70, ObjectType.PEDESTRIAN: 10,
                                               ObjectType.CYCLIST: 3}
    # the SDC's state at the current frame, straight from the proto
    np.testing.assert_allclose(s.positions[82, 10], [-7785.9165, -6683.4059, -184.0259], atol=1e-3)
    np.testing.assert_allclose(s.sizes[82, 10], [5.286, 2.332, 2.33], atol=1e-5)
    np.testing.assert_allclose(s.headings[82, 10], -1.54576147, atol=1e-6)
    assert s.positions.dtype == np.float32 and s.valid.dtype == np.bool_
    # a partly valid track: WOMD's -1 fill became zeros
    assert s.valid[6].sum() == 17
    assert not s.positions[6][~s.valid[6]].any() and not s.sizes[6][~s.valid[6]].any()
    assert s.objects_of_interest is not None and not s.objects_of_interest.any()


def test_sample_map_and_signals(sample_scene):
    s = sample_scene
    assert s.num_polylines == 301
    assert Counter(s.map_types.tolist()) == {
        P.LANE_SURFACE_STREET: 198, P.LANE_BIKE: 1, P.ROAD_LINE_BROKEN_SINGLE_WHITE: 24,
        P.ROAD_LINE_SOLID_SINGLE_WHITE: 18, P.ROAD_LINE_SOLID_SINGLE_YELLOW: 17, P.ROAD_EDGE_BOUNDARY: 15,
        P.ROAD_EDGE_MEDIAN: 13, P.STOP_SIGN: 8, P.CROSSWALK: 4, P.SPEED_BUMP: 3}
    assert s.map_ids[:5].tolist() == [3, 6, 7, 9, 12]
    stop = int(np.flatnonzero(s.map_ids == 594)[0])
    assert s.map_types[stop] == P.STOP_SIGN
    np.testing.assert_allclose(s.polyline(stop), [[-7884.1124, -6739.4959, -182.6659]], atol=1e-3)
    for i in np.flatnonzero(np.isin(s.map_types, [P.CROSSWALK, P.SPEED_BUMP])):
        poly = s.polyline(i)
        assert len(poly) >= 4 and np.array_equal(poly[0], poly[-1])  # closed
    assert s.signal_lane_ids.tolist() == [431, 432, 443, 445, 446, 447, 448, 449, 450, 455, 456, 457]
    assert s.signal_states.shape == (91, 12)
    frame10 = dict(zip(s.signal_lane_ids.tolist(), s.signal_states[10].tolist()))
    assert frame10[443] == SignalState.STOP and frame10[455] == SignalState.ARROW_STOP
    assert frame10[431] == SignalState.UNKNOWN
    np.testing.assert_allclose(s.signal_points[0], [-7811.1818, -6717.7574, -185.1502], atol=1e-3)


def _sample_payload() -> bytes:
    return read_record_at(SAMPLE, 0)


def _double_position(payload: bytes, value: float) -> int:
    pos = payload.find(struct.pack("<d", value))
    assert pos > 0
    return pos


def test_bad_records_are_named_failures_and_the_rest_still_read(tmp_path):
    good = _sample_payload()
    sdc_x = scenario_pb2.Scenario.FromString(good).tracks[82].states[10].center_x
    nan_scene = scene_to_womd_proto(hand_made_scene("nan", nan_track=3)).SerializeToString()
    other_proto = scenario_pb2.Track(id=5, object_type=1).SerializeToString()
    payloads = [good, good, b"\xff\xff\xff\xff garbage", other_proto, good, nan_scene, good, good]
    path = tmp_path / "mixed.tfrecord"
    offsets = write_records(path, payloads)

    def flip(pos: int, mask: int) -> None:
        with open(path, "r+b") as f:
            f.seek(pos)
            b = f.read(1)
            f.seek(pos)
            f.write(bytes([b[0] ^ mask]))

    # record 1: the lowest mantissa bit of a real coordinate in the payload
    flip(offsets[1] + 12 + _double_position(good, sdc_x), 0x01)
    # record 4: one byte of its payload CRC
    flip(offsets[5] - 1, 0x80)
    data = path.read_bytes()
    # what the flip does to a reader that does not check CRCs: a valid Scenario with a wrong value
    wrong = scenario_pb2.Scenario.FromString(data[offsets[1] + 12:offsets[2] - 4])
    assert wrong.scenario_id == "637f20cafde22ff8" and wrong.tracks[82].states[10].center_x != sdc_x
    path.write_bytes(data[:offsets[7] + 100])  # record 7 is cut short

    source = WomdSource(tmp_path)
    items = source.work_items()
    assert items == [f"{path}#{o}" for o in offsets]
    results = [list(source.read(item)) for item in items]
    assert all(len(r) == 1 for r in results)
    got = [r[0] for r in results]
    assert isinstance(got[0], Scene) and isinstance(got[6], Scene)
    np.testing.assert_allclose(got[6].positions[82, 10, 0], sdc_x, atol=1e-3)
    fails = {i: g for i, g in enumerate(got) if isinstance(g, Failure)}
    assert sorted(fails) == [1, 2, 3, 4, 5, 7]
    for i, f in fails.items():
        assert f.file == str(path) and f.record == str(offsets[i])
    assert fails[1].reason == "CRC mismatch in payload"
    assert fails[2].reason.startswith("not a Scenario proto: ")
    assert fails[3].reason.startswith("not a Scenario proto: ")
    assert fails[4].reason == "CRC mismatch in payload"
    assert "track '103'" in fails[5].reason and "non-finite positions in valid frame 30" in fails[5].reason
    assert fails[7].reason.startswith("truncated record")


def test_flipped_length_crc_is_reported_and_the_other_records_read(tmp_path):
    good = _sample_payload()
    path = tmp_path / "a.tfrecord"
    offsets = write_records(path, [good, good, good])
    with open(path, "r+b") as f:
        f.seek(offsets[1] + 8)
        b = f.read(1)
        f.seek(offsets[1] + 8)
        f.write(bytes([b[0] ^ 0x04]))
    source = WomdSource(str(path))
    items = source.work_items()
    # the scan resynchronises on the record after the bad header (both CRCs checked)
    assert items == [f"{path}#{o}" for o in offsets]
    first, second, third = (list(source.read(i))[0] for i in items)
    assert isinstance(first, Scene) and isinstance(third, Scene)
    assert isinstance(second, Failure) and second.reason == (
        f"CRC mismatch in length; skipped {offsets[2] - offsets[1]} bytes to the next valid record at byte "
        f"{offsets[2]}")
    assert second.record == str(offsets[1])


def test_inputs_file_dir_glob(tmp_path):
    for name in ("b.tfrecord-00001-of-00002", "a.tfrecord-00000-of-00002"):
        shutil.copy(SAMPLE, tmp_path / name)
    (tmp_path / "notes.txt").write_text("not a record")
    expected = [f"{tmp_path}/a.tfrecord-00000-of-00002#0", f"{tmp_path}/b.tfrecord-00001-of-00002#0"]
    assert WomdSource(tmp_path).work_items() == expected
    assert WomdSource(f"{tmp_path}/*.tfrecord-*").work_items() == expected
    assert WomdSource(tmp_path / "b.tfrecord-00001-of-00002").work_items() == expected[1:]
    assert index_records(tmp_path / "a.tfrecord-00000-of-00002") == [0]


def test_empty_or_missing_input_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        WomdSource(tmp_path).work_items()
    with pytest.raises(FileNotFoundError, match="nowhere"):
        WomdSource(tmp_path / "nowhere" / "*.tfrecord").work_items()


def test_bad_work_item_does_not_raise():
    (f,) = list(WomdSource(SAMPLE).read(SAMPLE))
    assert isinstance(f, Failure) and "path#<byte offset>" in f.reason


def test_scene_from_proto_checks():
    sc = scene_to_womd_proto(hand_made_scene())
    scene = scene_from_womd_proto(sc)
    assert scene.num_tracks == 5 and scene.current_index == 49
    del sc.tracks[1].states[-1]
    with pytest.raises(ValueError, match="track 101: 109 states for 110 timestamps"):
        scene_from_womd_proto(sc)
    sc = scene_to_womd_proto(hand_made_scene())
    sc.tracks_to_predict.add(track_index=9)
    with pytest.raises(ValueError, match="tracks_to_predict index 9 outside 5 tracks"):
        scene_from_womd_proto(sc)
