"""ScenarioNet reader: the real nuScenes-mini database, nested databases, dtype normalisation, bad files."""

from __future__ import annotations

import pickle
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from data_prep.scenarionet import ScenarioNetSource, feature_id, scene_from_scenarionet
from data_prep.source import Failure
from unitraj_awta.scene import ObjectType, PolylineType, Scene, SignalState, TrackRole, polylines_to_arrays

DB = Path("/work/shared/data/scenarionet/nuscenes_mini")
FILES = ["sd_nuscenes_v1.0-mini_scene-1094.pkl", "sd_nuscenes_v1.0-mini_scene-1100.pkl"]
P = PolylineType


@pytest.fixture(scope="module")
def sample_scenes() -> list[Scene]:
    source = ScenarioNetSource(DB)
    items = source.work_items()
    assert items == [str(DB / f) for f in FILES]
    scenes = [s for item in items for s in source.read(item)]
    assert all(isinstance(s, Scene) for s in scenes), scenes
    return scenes


def test_sample_database(sample_scenes):
    a, b = sample_scenes
    assert (a.scenario_id, b.scenario_id) == ("scene-1094", "scene-1100")
    assert (a.num_tracks, b.num_tracks) == (86, 33)
    assert (a.num_frames, a.current_index) == (196, 20)
    np.testing.assert_allclose(np.diff(a.timestamps), 0.1, atol=1e-9)
    assert Counter(a.object_type.tolist()) == {ObjectType.VEHICLE: 26, ObjectType.PEDESTRIAN: 55,
                                               ObjectType.CYCLIST: 5}
    for s in (a, b):
        assert s.track_ids[s.is_sdc].tolist() == ["ego"]
        assert not s.to_predict.any()  # nuScenes has no list: the sample builder's filter decides
        assert (s.role == TrackRole.UNSCORED).all()
        assert s.positions.dtype == np.float32 and s.sizes.dtype == np.float32 and s.valid.dtype == np.bool_
        assert s.signal_states is None and s.objects_of_interest is None
    ego = int(np.flatnonzero(a.is_sdc)[0])
    np.testing.assert_allclose(a.positions[ego, 0], [1526.53394, 1212.92469, 0.0], atol=1e-3)
    np.testing.assert_allclose(a.headings[ego, 0], 2.96713255, atol=1e-6)
    np.testing.assert_allclose(a.sizes[ego, 0], [1.73, 4.08, 1.56], atol=1e-6)  # as ScenarioNet wrote them
    assert a.valid[ego].all()
    assert a.num_polylines == 404 and b.num_polylines == 233
    assert Counter(a.map_types.tolist()) == {P.LANE_SURFACE_STREET: 288, P.ROAD_LINE_BROKEN_SINGLE_WHITE: 59,
                                             P.ROAD_LINE_SOLID_SINGLE_WHITE: 45, P.ROAD_LINE_SOLID_SINGLE_YELLOW: 12}
    assert len(np.unique(a.map_ids)) == 404
    assert a.map_ids[0] == feature_id("boundary_0")
    assert a.meta["dataset"] == "nuscenes" and a.meta["map"] == "singapore-hollandvillage"


def test_feature_ids_are_stable_and_keep_integers():
    assert feature_id("123") == 123 and feature_id(77) == 77
    h = feature_id("b16cf766-6587-49ac-8cb3-8e9ab409d425")
    assert h == feature_id("b16cf766-6587-49ac-8cb3-8e9ab409d425") and 0 <= h < 2 ** 63
    assert h != feature_id("boundary_0")


def _hand_made_sd(T: int = 30) -> dict:
    """A WOMD-converted-style scenario with every shape and dtype quirk ScenarioNet files have."""
    t = np.arange(T) * 0.1
    valid = np.ones(T)
    valid[:5] = 0.0
    car = {
        "type": "VEHICLE",
        "state": {"position": np.stack([t * 10, np.zeros(T), np.ones(T)], 1),     # float64 [T, 3]
                  "heading": np.zeros((T, 1)),                                   # [T, 1]
                  "velocity": np.tile([10.0, 0.0], (T, 1)),
                  "valid": valid,                                                # float
                  "length": np.full((T, 1), 4.5), "width": np.full((T, 1), 2.0), "height": np.full(T, 1.5)},
        "metadata": {},
    }
    cone = {
        "type": "TRAFFIC_CONE",
        "state": {"position": np.tile([3.0, 4.0], (T, 1)).tolist(),               # list of 2D points
                  "heading": [0.0] * T, "velocity": np.zeros((T, 2), np.float32),
                  "valid": np.ones(T, bool), "size": np.tile([0.4, 0.4, 0.7], (T, 1))},
        "metadata": {},
    }
    return {
        "id": "hand", "version": "test", "length": T,
        "metadata": {"scenario_id": "hand", "dataset": "waymo", "ts": t, "sdc_id": "7",
                     "current_time_index": 10, "tracks_to_predict": {"7": {"track_index": 0}},
                     "objects_of_interest": ["9"]},
        "tracks": {"7": car, "9": cone},
        "map_features": {
            "100": {"type": "LANE_SURFACE_STREET", "polyline": [[0, 0], [10, 0], [20, 0]],  # 2D list
                    "polygon": [[0, -2], [20, -2], [20, 2], [0, 2]]},
            "101": {"type": "ROAD_EDGE_BOUNDARY", "polyline": np.array([[0, -5, 0.2], [20, -5, 0.2]], np.float32)},
            "102": {"type": "STOP_SIGN", "position": np.array([20.0, 1.0, 0.0]), "lane": [100]},
            "103": {"type": "CROSSWALK", "polygon": [[22, -3], [25, -3], [25, 3], [22, 3]]},
            "104": {"type": "DRIVEWAY", "polygon": np.array([[5, 5, 0], [8, 5, 0], [8, 9, 0]])},
            "105": {"type": "SOMETHING_NEW", "polyline": [[0, 0], [1, 1]]},
            "106": {"type": "UNKNOWN_LINE", "polyline": []},
        },
        "dynamic_map_states": {
            "100": {"type": "TRAFFIC_LIGHT", "lane": 100, "stop_point": np.array([20.0, 0.0, 0.0]),
                    "state": {"object_state": ["LANE_STATE_GO"] * 12 + ["LANE_STATE_STOP"] * 10 + [None] * 8}},
        },
    }


def test_dtypes_and_shapes_are_normalised():
    s = scene_from_scenarionet(_hand_made_sd())
    assert (s.num_tracks, s.num_frames, s.current_index) == (2, 30, 10)
    assert s.track_ids.tolist() == ["7", "9"] and s.is_sdc.tolist() == [True, False]
    assert s.object_type.tolist() == [ObjectType.VEHICLE, ObjectType.OTHER]
    assert s.to_predict.tolist() == [True, False] and s.role.tolist() == [TrackRole.SCORED, TrackRole.UNSCORED]
    assert s.objects_of_interest.tolist() == [False, True]
    for name, shape in (("positions", (2, 30, 3)), ("headings", (2, 30)), ("velocities", (2, 30, 2)),
                        ("sizes", (2, 30, 3))):
        arr = getattr(s, name)
        assert arr.shape == shape and arr.dtype == np.float32, name
    assert s.valid.dtype == np.bool_ and s.valid[0].tolist() == [False] * 5 + [True] * 25
    assert not s.positions[0, :5].any() and not s.sizes[0, :5].any()  # invalid frames zeroed
    np.testing.assert_allclose(s.sizes[0, 10], [4.5, 2.0, 1.5])
    np.testing.assert_allclose(s.sizes[1, 0], [0.4, 0.4, 0.7])
    np.testing.assert_allclose(s.positions[1, 3], [3.0, 4.0, 0.0])
    # map: the unknown type and the empty polyline are skipped (and counted)
    assert s.map_ids.tolist() == [100, 101, 102, 103, 104] and s.meta["skipped_map_features"] == 2
    assert s.map_types.tolist() == [P.LANE_SURFACE_STREET, P.ROAD_EDGE_BOUNDARY, P.STOP_SIGN, P.CROSSWALK,
                                    P.DRIVEWAY]
    np.testing.assert_allclose(s.polyline(0), [[0, 0, 0], [10, 0, 0], [20, 0, 0]])  # centerline, not outline
    np.testing.assert_allclose(s.polyline(2), [[20, 1, 0]])
    assert len(s.polyline(3)) == 5 and np.array_equal(s.polyline(3)[0], s.polyline(3)[-1])
    assert len(s.polyline(4)) == 4
    assert s.signal_lane_ids.tolist() == [100]
    assert s.signal_states[:, 0].tolist() == [SignalState.GO] * 12 + [SignalState.STOP] * 10 + [0] * 8
    np.testing.assert_allclose(s.signal_points, [[20, 0, 0]])


def _scene_arrays(s: Scene) -> dict[str, np.ndarray]:
    return {name: getattr(s, name) for name in ("positions", "velocities", "headings", "sizes", "valid",
                                                "object_type", "map_points", "map_offsets")}


def test_tracks_and_map_read_at_once_equal_the_one_by_one_reading():
    """The reader stacks the tracks' states and the map in whole-scene operations when the tracks are
    alike; a track shaped otherwise sends it down the per-track path: the same bytes either way."""
    with open(DB / FILES[0], "rb") as f:
        sd = pickle.load(f)
    for t in sd["tracks"].values():  # values in invalid frames, which the reader must zero
        st = t["state"]
        for key in ("position", "velocity", "heading", "length"):
            st[key][st["valid"] <= 0.5] = 7.0
    fast = _scene_arrays(scene_from_scenarionet(sd))
    assert not fast["sizes"][~fast["valid"]].any()
    # what either path must give: each state rounded once to float32, zero in invalid frames
    valid = np.stack([t["state"]["valid"] > 0.5 for t in sd["tracks"].values()])
    assert fast["valid"].tolist() == valid.tolist()
    for name, key in (("positions", "position"), ("velocities", "velocity"), ("headings", "heading")):
        raw = np.stack([t["state"][key] for t in sd["tracks"].values()]).astype(np.float32)
        want = np.where(valid.reshape(valid.shape + (1,) * (raw.ndim - 2)), raw, np.float32(0))
        assert fast[name].tobytes() == want.tobytes(), name
    tid = next(iter(sd["tracks"]))
    st = sd["tracks"][tid]["state"]
    st["heading"] = st["heading"].reshape(-1, 1)  # [T, 1] here, [T] elsewhere: accepted, not stackable
    st["position"] = st["position"].tolist()  # a list, read as an array
    for feat in sd["map_features"].values():  # lists of 2D points: padded with z = 0 as before
        if feat.get("polyline") is not None and np.shape(feat["polyline"])[1:] == (2,):
            feat["polyline"] = np.asarray(feat["polyline"], np.float32)
            break
    slow = _scene_arrays(scene_from_scenarionet(sd))
    for name, arr in fast.items():
        assert arr.dtype == slow[name].dtype and arr.tobytes() == slow[name].tobytes(), name


def test_polylines_to_arrays_is_one_rounding_per_point_whatever_the_path():
    rng = np.random.default_rng(0)
    lines = [rng.normal(size=(n, w)) * 1e3 for n, w in ((3, 2), (4, 2), (1, 3), (0, 2), (5, 3), (2, 2))]
    lines[4] = lines[4].astype(np.float32)
    fast_pts, fast_offs = polylines_to_arrays(lines)
    # an integer polyline sends the list down the general, polyline-by-polyline path
    slow_pts, slow_offs = polylines_to_arrays([*lines, np.array([[1, 2, 3]])])
    assert fast_pts.dtype == np.float32 and fast_pts.tobytes() == slow_pts[:-1].tobytes()
    assert fast_offs.tolist() == slow_offs[:-1].tolist() == [0, 3, 7, 8, 8, 13, 15]
    assert not fast_pts[:7, 2].any() and fast_pts[7, 2] == np.float32(lines[2][0, 2])


def test_current_index_defaults_by_dataset():
    sd = _hand_made_sd(T=120)
    del sd["metadata"]["current_time_index"]
    assert scene_from_scenarionet(sd).current_index == 10  # waymo
    sd["metadata"]["dataset"] = "av2"
    assert scene_from_scenarionet(sd).current_index == 49
    sd["metadata"]["dataset"] = "nuplan"
    assert scene_from_scenarionet(sd).current_index == 20


def test_empty_tracks_to_predict_leaves_to_predict_all_false():
    sd = _hand_made_sd()
    sd["metadata"]["tracks_to_predict"] = {}
    s = scene_from_scenarionet(sd)
    assert not s.to_predict.any() and (s.role == TrackRole.UNSCORED).all()


def _dump(path: Path, obj) -> None:
    with open(path, "wb") as f:
        pickle.dump(obj, f)


def test_nested_database_bad_files_and_the_rest_still_read(tmp_path):
    """A merged database: its mapping points into two sub-databases (one beside it)."""
    top = tmp_path / "merged"
    sub = top / "nuscenes"
    other = tmp_path / "other_db"
    shutil.copytree(DB, sub)
    other.mkdir()
    nan = _hand_made_sd()
    nan["tracks"]["7"]["state"]["position"][12, 1] = np.nan
    _dump(other / "sd_nan.pkl", nan)
    _dump(other / "sd_good.pkl", _hand_made_sd())
    _dump(other / "sd_list.pkl", [1, 2, 3])
    (other / "sd_broken.pkl").write_bytes(b"\x80\x04 truncated")
    broken_track = _hand_made_sd()
    broken_track["tracks"]["9"]["state"]["heading"] = np.zeros(29)
    _dump(other / "sd_short.pkl", broken_track)
    mapping = {f: "nuscenes" for f in FILES}
    mapping.update({f: "../other_db" for f in
                    ("sd_nan.pkl", "sd_good.pkl", "sd_list.pkl", "sd_broken.pkl", "sd_short.pkl", "sd_gone.pkl")})
    _dump(top / "dataset_mapping.pkl", mapping)
    _dump(top / "dataset_summary.pkl", {f: {} for f in mapping})

    source = ScenarioNetSource(top)
    items = source.work_items()
    assert items == sorted(items) and len(items) == 8
    assert str(sub / FILES[0]) in items and str(other / "sd_good.pkl") in items
    out = {Path(i).name: list(source.read(i)) for i in items}
    assert all(len(v) == 1 for v in out.values())
    out = {k: v[0] for k, v in out.items()}
    assert {k for k, v in out.items() if isinstance(v, Scene)} == set(FILES) | {"sd_good.pkl"}
    for name in ("sd_nan.pkl", "sd_list.pkl", "sd_broken.pkl", "sd_short.pkl", "sd_gone.pkl"):
        f = out[name]
        assert isinstance(f, Failure) and f.record == name and Path(f.file).name == name
    assert "track '7'" in out["sd_nan.pkl"].reason and "non-finite positions in valid frame 12" in out["sd_nan.pkl"].reason
    assert out["sd_list.pkl"].reason == "not a ScenarioNet scenario: a pickled list"
    assert out["sd_broken.pkl"].reason.startswith("cannot unpickle")
    assert "track '9': state 'heading' has 29 frames, expected 30" in out["sd_short.pkl"].reason
    assert out["sd_gone.pkl"].reason.startswith("missing scenario file")


def test_database_without_mapping_uses_the_summary_or_the_files(tmp_path):
    db = tmp_path / "db"
    shutil.copytree(DB, db)
    (db / "dataset_mapping.pkl").unlink()
    assert ScenarioNetSource(db).work_items() == [str(db / f) for f in FILES]
    (db / "dataset_summary.pkl").unlink()
    assert ScenarioNetSource(db).work_items() == [str(db / f) for f in FILES]


def test_empty_or_missing_input_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        ScenarioNetSource(tmp_path).work_items()
    with pytest.raises(FileNotFoundError, match="nowhere"):
        ScenarioNetSource(tmp_path / "nowhere").work_items()
