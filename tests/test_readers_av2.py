"""AV2 reader: the real sample scenario (checked against av2's own loader), and bad inputs."""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from data_prep.av2 import DEFAULT_SIZES, Av2Source, boundary_ids, scene_from_av2
from data_prep.source import Failure
from unitraj_awta.scene import ObjectType, PolylineType, Scene, TrackRole

SID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
SAMPLE_DIR = Path("/work/shared/data/av2") / SID
PARQUET = SAMPLE_DIR / f"scenario_{SID}.parquet"
MAP_JSON = SAMPLE_DIR / f"log_map_archive_{SID}.json"
P = PolylineType


@pytest.fixture(scope="module")
def sample_scene() -> Scene:
    source = Av2Source(SAMPLE_DIR.parent)
    assert source.work_items() == [str(SAMPLE_DIR)]
    (scene,) = list(source.read(str(SAMPLE_DIR)))
    assert isinstance(scene, Scene), scene
    return scene


def test_sample_tracks(sample_scene):
    s = sample_scene
    assert s.scenario_id == SID and s.source == "av2"
    assert (s.num_tracks, s.num_frames, s.current_index) == (58, 110, 49)
    np.testing.assert_allclose(np.diff(s.timestamps), 0.1, atol=1e-6)
    assert s.timestamps[0] == 0.0 and s.meta["start_timestamp_ns"] == 315986559459579008.0
    assert s.meta["city"] == "austin" and s.meta["focal_track_id"] == "138951"
    assert s.track_ids[s.role == TrackRole.FOCAL].tolist() == ["138951"]
    assert s.track_ids[s.role == TrackRole.SCORED].tolist() == ["139344"]
    assert s.track_ids[s.to_predict].tolist() == ["138951", "139344"]
    assert Counter(s.role.tolist()) == {TrackRole.FRAGMENT: 51, TrackRole.UNSCORED: 5,
                                        TrackRole.SCORED: 1, TrackRole.FOCAL: 1}
    assert s.track_ids[s.is_sdc].tolist() == ["AV"]
    # vehicle 32 -> VEHICLE, pedestrian 12 -> PEDESTRIAN, static 8 + riderless_bicycle 4 + background 2 -> OTHER
    assert Counter(s.object_type.tolist()) == {ObjectType.VEHICLE: 32, ObjectType.PEDESTRIAN: 12,
                                               ObjectType.OTHER: 14}
    av = int(np.flatnonzero(s.is_sdc)[0])
    np.testing.assert_allclose(s.positions[av, 0], [-433.710315, 1326.42298, 0.0], atol=1e-3)
    np.testing.assert_allclose(s.velocities[av, 0], [0.387826, 5.870244], atol=1e-5)
    np.testing.assert_allclose(s.headings[av, 0], 1.502292, atol=1e-6)
    np.testing.assert_allclose(s.sizes[av, 0], DEFAULT_SIZES["vehicle"])
    assert s.valid.sum() == 2434  # one row per valid state
    assert not s.positions[~s.valid].any() and not s.sizes[~s.valid].any()


def test_sample_matches_av2s_own_loader(sample_scene):
    from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet

    scenario = load_argoverse_scenario_parquet(PARQUET)
    s = sample_scene
    np.testing.assert_allclose(s.timestamps * 1e9 + s.meta["start_timestamp_ns"], scenario.timestamps_ns, rtol=0,
                               atol=1e3)
    assert sorted(t.track_id for t in scenario.tracks) == s.track_ids.tolist()
    row = {tid: i for i, tid in enumerate(s.track_ids)}
    for track in scenario.tracks:
        i = row[track.track_id]
        steps = [st.timestep for st in track.object_states]
        assert np.flatnonzero(s.valid[i]).tolist() == sorted(steps)
        assert s.role[i] == track.category.value
        for st in track.object_states:
            np.testing.assert_allclose(s.positions[i, st.timestep, :2], st.position, atol=1e-3)
            np.testing.assert_allclose(s.velocities[i, st.timestep], st.velocity, atol=1e-5)
            np.testing.assert_allclose(s.headings[i, st.timestep], st.heading, atol=1e-6)


def test_sample_map(sample_scene):
    from av2.map.map_api import ArgoverseStaticMap

    s = sample_scene
    static_map = ArgoverseStaticMap.from_json(MAP_JSON)
    lanes = np.isin(s.map_types, [P.LANE_SURFACE_STREET, P.LANE_BIKE])
    assert lanes.sum() == 71 and (s.map_types == P.LANE_BIKE).sum() == 37
    assert (s.map_types == P.CROSSWALK).sum() == 6 and (s.map_types == P.DRIVABLE_AREA).sum() == 2
    assert s.num_polylines == 71 * 3 + 6 + 2
    # boundaries by mark type: NONE 92 -> unknown, DASHED_YELLOW 20, SOLID_WHITE 13, DASHED_WHITE 13,
    # DOUBLE_SOLID_YELLOW 4
    assert Counter(s.map_types[s.map_ids < 0].tolist()) == {
        P.ROAD_LINE_UNKNOWN: 92, P.ROAD_LINE_BROKEN_SINGLE_YELLOW: 20, P.ROAD_LINE_SOLID_SINGLE_WHITE: 13,
        P.ROAD_LINE_BROKEN_SINGLE_WHITE: 13, P.ROAD_LINE_SOLID_DOUBLE_YELLOW: 4}
    assert len(np.unique(s.map_ids)) == s.num_polylines
    by_id = {int(m): k for k, m in enumerate(s.map_ids)}
    lane = by_id[205119120]  # a bike lane: DASHED_YELLOW left, SOLID_WHITE right
    left, right = (by_id[int(b[0])] for b in boundary_ids(np.array([205119120])))
    assert s.map_types[lane] == P.LANE_BIKE
    assert s.map_types[left] == P.ROAD_LINE_BROKEN_SINGLE_YELLOW and s.map_types[right] == P.ROAD_LINE_SOLID_SINGLE_WHITE
    np.testing.assert_allclose(s.polyline(left)[0], [-439.37, 1317.39, 22.27], atol=1e-4)
    np.testing.assert_allclose(s.polyline(right)[0], [-437.7, 1317.28, 22.35], atol=1e-4)
    # av2's centerline (with z from the boundaries), not the JSON's z=0 one
    for lane_id in static_map.vector_lane_segments:
        np.testing.assert_allclose(s.polyline(by_id[lane_id]), static_map.get_lane_segment_centerline(lane_id),
                                   atol=1e-4)
    assert s.polyline(lane)[:, 2].min() > 20
    crosswalk = s.polyline(by_id[13294505])
    np.testing.assert_allclose(crosswalk, static_map.vector_pedestrian_crossings[13294505].polygon, atol=1e-4)
    assert len(crosswalk) == 5 and np.array_equal(crosswalk[0], crosswalk[-1])
    for i in np.flatnonzero(s.map_types == P.DRIVABLE_AREA):
        assert np.array_equal(s.polyline(i)[0], s.polyline(i)[-1])


def _variant(root: Path, name: str, table: pd.DataFrame | None, with_map: bool = True) -> Path:
    d = root / name
    d.mkdir()
    if table is not None:
        table.to_parquet(d / f"scenario_{name}.parquet")
    if with_map:
        shutil.copy(MAP_JSON, d / f"log_map_archive_{name}.json")
    return d


def test_bad_scenarios_are_named_failures_and_the_rest_still_read(tmp_path):
    root = tmp_path / "val"
    shutil.copytree(SAMPLE_DIR, root / SID)
    df = pd.read_parquet(PARQUET)
    _variant(root, "b-missing-column", df.drop(columns=["heading"]))
    _variant(root, "c-missing-map", df, with_map=False)
    nan = df.copy()
    row = int(np.flatnonzero((nan["track_id"] == "139344") & (nan["timestep"] == 7))[0])
    nan.loc[row, "position_x"] = np.nan
    _variant(root, "d-nan", nan)
    _variant(root, "e-no-parquet", None)
    (root / ".hidden").mkdir()
    (root / "README.txt").write_text("not a scenario")

    source = Av2Source(root)
    items = source.work_items()
    assert [Path(i).name for i in items] == [SID, "b-missing-column", "c-missing-map", "d-nan", "e-no-parquet"]
    got = [list(source.read(item)) for item in items]
    assert all(len(g) == 1 for g in got)
    got = [g[0] for g in got]
    assert isinstance(got[0], Scene) and got[0].num_tracks == 58
    for item, f in zip(items[1:], got[1:]):
        assert isinstance(f, Failure) and f.file == item and f.record == Path(item).name
    assert got[1].reason == "missing column 'heading' in scenario_b-missing-column.parquet"
    assert got[2].reason.startswith("missing map JSON log_map_archive_c-missing-map.json in ")
    assert "track '139344'" in got[3].reason and "non-finite positions in valid frame 7" in got[3].reason
    assert got[4].reason.startswith("missing scenario parquet")


def test_corrupt_files_do_not_raise(tmp_path):
    d = tmp_path / "x"
    d.mkdir()
    (d / "scenario_x.parquet").write_bytes(b"not parquet at all")
    shutil.copy(MAP_JSON, d / "log_map_archive_x.json")
    (f,) = list(Av2Source(tmp_path).read(str(d)))
    assert isinstance(f, Failure) and f.record == "x" and f.reason


def test_single_scenario_directory_as_input():
    assert Av2Source(SAMPLE_DIR).work_items() == [str(SAMPLE_DIR)]


def test_empty_or_missing_input_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match=str(tmp_path)):
        Av2Source(tmp_path).work_items()
    with pytest.raises(FileNotFoundError, match="nowhere"):
        Av2Source(tmp_path / "nowhere").work_items()


def test_scene_from_av2_names_the_missing_map_json(tmp_path):
    with pytest.raises(ValueError, match="missing map JSON log_map_archive_zz.json"):
        scene_from_av2(PARQUET, tmp_path / "log_map_archive_zz.json")


def test_object_type_and_size_table():
    from data_prep.av2 import OBJECT_TYPES

    assert OBJECT_TYPES["bus"] == ObjectType.VEHICLE and OBJECT_TYPES["motorcyclist"] == ObjectType.CYCLIST
    assert OBJECT_TYPES["riderless_bicycle"] == ObjectType.OTHER and OBJECT_TYPES["unknown"] == ObjectType.OTHER
    assert DEFAULT_SIZES["bus"][0] > DEFAULT_SIZES["vehicle"][0] > DEFAULT_SIZES["cyclist"][0]


def test_every_av2_enum_value_has_a_mapping():
    from av2.datasets.motion_forecasting.data_schema import ObjectType as Av2ObjectType
    from av2.map.lane_segment import LaneMarkType, LaneType

    from data_prep.av2 import LANE_TYPES, MARK_TYPES, OBJECT_TYPES

    assert set(OBJECT_TYPES) == {t.value for t in Av2ObjectType}
    assert set(MARK_TYPES) == {t.value for t in LaneMarkType}
    assert set(LANE_TYPES) == {t.value for t in LaneType}
    assert MARK_TYPES["DOUBLE_DASH_YELLOW"] == P.ROAD_LINE_BROKEN_DOUBLE_YELLOW
    assert MARK_TYPES["SOLID_DASH_YELLOW"] == P.ROAD_LINE_PASSING_DOUBLE_YELLOW
    assert LANE_TYPES["BUS"] == P.LANE_SURFACE_STREET and LANE_TYPES["BIKE"] == P.LANE_BIKE
