"""Samples as UniTraj makes them: the same agents, futures and map polyline counts as UniTraj's own
preprocessing on its own 61 nuScenes samples, and the rules on hand-made scenes.

Reference: `tests/fixtures/unitraj_nuscenes61.npz`, UniTraj's output on
`../shared/data/scenarionet/unitraj_nuscenes61/` (UniTraj's `unitraj/data_samples/nuscenes` at commit
dea7c74). Made by `benchmarks/unitraj_anchor.py --fixture` (2026-12-14), which runs UniTraj's own
`BaseDataset.preprocess / process / postprocess` (vita-epfl/UniTraj dea7c74, `unitraj/datasets/`) with
its `config.yaml` + `method/wayformer.yaml` / `method/MTR.yaml` and `remove_outliers=False`, in a scratch
venv outside the repository; metadrive's package `__init__` (pygame, panda3d) and scenarionet (not on
PyPI) are bypassed, only their type constants and pickle readers being needed. It holds per sample the
predicted track, its future (x, y in the agent frame) and mask, and the number of non-empty map
polylines and points at both sizes; and, for the same scenes with `tracks_to_predict` deleted from the
metadata, the tracks UniTraj's filter selects.

UniTraj pads tracks shorter than its 81-frame window at the front, which moves its current frame in the
10 short scenes (raw frame 5/10/15 instead of 20); we do not, so futures, maps and filtered agents are
compared on the 51 full-length scenes, and only the agent ids on all 61.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from benchmarks.unitraj_anchor import copy_without_tracks_to_predict
from data_prep.presets import sample_config
from data_prep.scenarionet import ScenarioNetSource
from tests.helpers.known_scenes import straight_scene
from unitraj_awta.data import unitraj_map
from unitraj_awta.data.samples import SampleConfig, build_samples, path_length
from unitraj_awta.data.unitraj_map import interpolate_from_start, split_pieces
from unitraj_awta.scene import ObjectType, PolylineType, polylines_to_arrays

DB = Path("/work/shared/data/scenarionet/unitraj_nuscenes61")
FIXTURE = Path(__file__).parent / "fixtures" / "unitraj_nuscenes61.npz"
FULL_LENGTH = 81

needs_db = pytest.mark.skipif(not DB.is_dir(), reason=f"{DB} not present")


def _cfg(preset: str, **kw) -> SampleConfig:
    return dataclasses.replace(sample_config(preset, source="scenarionet"), **kw)  # UniTraj's window


@pytest.fixture(scope="module")
def ref() -> dict:
    with np.load(FIXTURE) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def scenes() -> dict:
    src = ScenarioNetSource(DB)
    return {Path(item).name: scene for item in src.work_items() for scene in src.read(item)}


def _samples(scenes: dict, cfg: SampleConfig) -> dict:
    out = {}
    for name, scene in scenes.items():
        got = build_samples(scene, cfg)[0]
        assert len(got) <= 1
        if got:
            out[name] = got[0]
    return out


@needs_db
def test_same_agents_futures_and_map_counts_as_unitraj(ref, scenes):
    way, mtr = _samples(scenes, _cfg("wayformer")), _samples(scenes, _cfg("mtr"))
    files = list(ref["scenario_file"])
    assert sorted(way) == sorted(files) and sorted(mtr) == sorted(files)  # all 61 scenes, one sample each
    full = 0
    for i, name in enumerate(files):
        s, m = way[name], mtr[name]
        assert (s.scenario_id, s.track_id) == (ref["scenario_id"][i], ref["track_id"][i])
        if scenes[name].num_frames < FULL_LENGTH:
            continue
        full += 1
        assert s.target_mask.all() and ref["future_mask"][i].all()
        np.testing.assert_allclose(s.target[:, :2], ref["future"][i], atol=1e-4, rtol=0)
        np.testing.assert_array_equal(m.target, s.target)
        assert s.map_types.shape[0] == ref["polylines_wayformer"][i], name
        assert m.map_types.shape[0] == ref["polylines_mtr"][i], name
        assert np.diff(s.map_offsets).max() <= 30 and np.diff(m.map_offsets).max() <= 20
    assert full == 51


@needs_db
def test_whole_scene_filter_selects_unitraj_agents(ref, scenes, tmp_path):
    """Scenes without a list of tracks to predict: UniTraj's filter on whole-scene values."""
    db = tmp_path / "db"
    files, removed = copy_without_tracks_to_predict(DB, db)
    assert removed == files > 0  # every scenario had its list
    expected: dict[str, list[str]] = {}
    for name, tid in zip(ref["filter_file"], ref["filter_track_id"]):
        expected.setdefault(str(name), []).append(str(tid))
    src = ScenarioNetSource(db)
    total = {"unitraj": 0, "window": 0}
    differs = 0
    for item in src.work_items():
        for scene in src.read(item):
            if scene.num_frames < FULL_LENGTH:
                continue
            assert not scene.to_predict.any()
            want = sorted(expected.get(Path(item).name, []))
            got = sorted(s.track_id for s in build_samples(scene, _cfg("wayformer"))[0])
            assert got == want, item
            window = sorted(s.track_id for s in build_samples(scene, _cfg("wayformer", agent_filter="window"))[0])
            differs += window != want
            total["unitraj"] += len(got)
            total["window"] += len(window)
    assert total["unitraj"] == 208
    assert differs >= 1  # the window rule is a different rule (1 scene of 51 here; docs/samples.md)


@needs_db
def test_map_near_the_agents_and_the_first_radius_change_no_byte(scenes, monkeypatch):
    """Both rules compute UniTraj's map points only within reach of the agents, and the split rule
    starts its radius from an estimate: the scene's pieces and each sample's choice are those of the
    whole map computed from the smallest radius."""
    picked = list(scenes.values())[::5]  # 13 scenes, some needing a larger radius than the first
    fast = {p: [build_samples(s, _cfg(p))[0] for s in picked] for p in ("wayformer", "mtr")}
    whole = unitraj_map.unitraj_points
    monkeypatch.setattr(unitraj_map, "unitraj_points", lambda scene, cfg, foci, reach, *a: whole(
        scene, cfg, foci, np.inf, *a))
    monkeypatch.setattr(unitraj_map, "_first_radius", lambda r, size, dist, rho, cfg: rho)
    for preset, got in fast.items():
        for samples, scene in zip(got, picked):
            ref_samples = build_samples(scene, _cfg(preset))[0]
            assert len(samples) == len(ref_samples) == 1
            a, b = samples[0], ref_samples[0]
            for name in ("points", "offsets", "types", "center"):
                assert getattr(a.map_source, name).tobytes() == getattr(b.map_source, name).tobytes(), name
            assert a.map_index.tolist() == b.map_index.tolist()
            assert a.map_points.tobytes() == b.map_points.tobytes()


# --------------------------------------------------------------------------------------------------
# the rules on hand-made scenes


def test_whole_scene_filter_reads_the_whole_track():
    scene = straight_scene(num_frames=111)
    scene.to_predict[:] = False
    # the SDC (a vehicle) stands still in the window (frames 0..80) and moves 10 m after it
    scene.positions[2, :, 0] = -220.0
    scene.positions[2, 100:, 0] = -220.0 + np.arange(11) * 1.0
    np.testing.assert_allclose(path_length(scene)[2], 10.0, atol=1e-4)
    got = sorted(s.track_id for s in build_samples(scene, SampleConfig(current_frame=20))[0])
    assert got == ["car", "ego"]  # whole scene: the SDC moved 10 m
    got = sorted(s.track_id for s in build_samples(scene, SampleConfig(current_frame=20, agent_filter="window"))[0])
    assert got == ["car"]  # window: it did not move
    # valid in fewer than half of the scene's frames (51 of 111): dropped by the whole-scene rule only
    scene.valid[2, 51:] = False
    scene.positions[2, 45:51, 0] = -220.0 + np.arange(6) * 1.0
    assert sorted(s.track_id for s in build_samples(scene, SampleConfig(current_frame=20))[0]) == ["car"]
    got = sorted(s.track_id for s in build_samples(scene, SampleConfig(current_frame=20, agent_filter="window"))[0])
    assert got == ["car", "ego"]  # 51 of the window's 81 frames, 5 m from its current position


def test_path_length_bridges_invalid_frames():
    scene = straight_scene()
    scene.valid[0, 10:30] = False  # 20 frames of 1 m missing: the gap counts as a straight line
    np.testing.assert_allclose(path_length(scene)[0], 80.0, atol=1e-3)


def test_box_rule_keeps_runs_inside_the_box_and_thins_them():
    """One dense lane (0.25 m points) through the box, crossing it twice; a stop sign outside."""
    scene = straight_scene()
    x = np.arange(-400.0, 0.0 + 1e-9, 0.25)
    lane = np.stack([x, np.where(x < -200, 0.0, 150.0), np.zeros_like(x)], -1)  # leaves the box at x=-200
    pts, offs = polylines_to_arrays([lane, np.array([[400.0, 0.0, 0.0]])])
    scene.map_points, scene.map_offsets = pts, offs
    cfg = SampleConfig(max_points=30, map_range=100.0)
    s = build_samples(scene, cfg)[0][0]
    # agent at x=-180: box x in (-250, -50) x y in (-100, 100) around -150; the lane is inside for x in (-250, -200)
    assert s.map_types.tolist() == [PolylineType.LANE_SURFACE_STREET]
    run = lane[(lane[:, 0] > -250) & (lane[:, 0] < -200)]
    assert s.map_offsets.tolist() == [0, 30]
    want = run[np.linspace(0, len(run) - 1, 30, dtype=int)]
    np.testing.assert_allclose(s.map_points[:, 0], want[:, 0] + 180.0, atol=1e-3)


def test_box_rule_interpolates_lanes_with_few_points_and_road_lines():
    scene = straight_scene()  # lane of 61 raw points 10 m apart
    short = np.array([[-190.0, 2.0, 1.0], [-185.0, 2.0, 2.0]])  # a 2-point road line, 5 m, climbing 1 m
    pts, offs = polylines_to_arrays([scene.polyline(0), short])
    scene.map_points, scene.map_offsets = pts, offs
    scene.map_types = np.array([PolylineType.LANE_SURFACE_STREET, PolylineType.ROAD_LINE_SOLID_SINGLE_WHITE],
                               np.int8)
    s = build_samples(scene, SampleConfig(max_points=30))[0][0]
    counts = np.diff(s.map_offsets)
    # the lane has >= 30 raw points: kept raw (x = -250..-60 step 10, 20 points: -250 is on the edge)
    assert counts.tolist() == [19, 10]
    np.testing.assert_allclose(np.diff(s.map_points[:19, 0]), 10.0, atol=1e-4)
    # the road line: every 0.5 m from its start, its end point dropped (UniTraj's interpolate_polyline)
    np.testing.assert_allclose(s.map_points[19:, 0], -10.0 + 0.5 * np.arange(10), atol=1e-4)
    # z: the lane's as it is, the road line's interpolated too (relative to the agent's z = 1.5)
    np.testing.assert_allclose(s.map_points[:19, 2], -1.0, atol=1e-6)
    np.testing.assert_allclose(s.map_points[19:, 2], -0.5 + 0.1 * np.arange(10), atol=1e-6)
    split = build_samples(scene, SampleConfig(max_points=20, map_selection="split"))[0][0]
    line = split.map_types == PolylineType.ROAD_LINE_SOLID_SINGLE_WHITE
    assert line.sum() == 1
    g = int(np.flatnonzero(line)[0])
    np.testing.assert_allclose(split.map_points[split.map_offsets[g]:split.map_offsets[g + 1], 1:],
                               np.stack([np.full(10, 2.0), -0.5 + 0.1 * np.arange(10)], -1), atol=1e-6)
    # with max_points > 61 the lane has "few" points and is interpolated too
    s = build_samples(scene, SampleConfig(max_points=80))[0][0]
    assert np.diff(s.map_offsets)[0] == 80  # 199.5 m of 0.5 m points inside the box, thinned to 80


def test_interpolate_from_start_matches_np_arange():
    pts = np.array([[0, 0, 0], [3, 4, 2], [3, 4, 2], [3, 5, 2], [7, 7, 7]], np.float64)
    offs = np.array([0, 4, 5])
    out, new = interpolate_from_start(pts, offs, 0.5)
    assert new.tolist() == [0, 12, 13]  # arange(0, 6, 0.5) has 12 values; one point stays one point
    np.testing.assert_allclose(out[:10, :2], np.stack([np.arange(10) * 0.3, np.arange(10) * 0.4], -1), atol=1e-9)
    np.testing.assert_allclose(out[10:12, :2], [[3, 4], [3, 4.5]], atol=1e-9)
    np.testing.assert_allclose(out[12], [7, 7, 7])


def test_split_rule_breaks_at_gaps_and_polylines():
    a = np.stack([np.arange(45) * 0.5, np.zeros(45), np.zeros(45)], -1)
    a[30:, 0] += 5.0  # a 5.5 m gap after 30 points
    b = np.stack([a[-1, 0] + 0.5 + np.arange(5) * 0.5, np.zeros(5), np.zeros(5)], -1)  # touches a's end
    pts, offs = polylines_to_arrays([a, b])
    piece_offsets, poly = split_pieces(pts.astype(np.float64), offs, 1.0, 20)
    # a: 30 points -> 20 + 10, gap, 15 -> 15; b starts a new piece though it is 0.5 m from a's end
    assert np.diff(piece_offsets).tolist() == [20, 10, 15, 5] and poly.tolist() == [0, 0, 0, 1]


def test_split_rule_keeps_the_nearest_pieces_at_any_range():
    scene = straight_scene()
    far = np.array([[5000.0, 0.0, 0.0], [5000.5, 0.0, 0.0]])
    pts, offs = polylines_to_arrays([scene.polyline(0), scene.polyline(1), far])
    scene.map_points, scene.map_offsets = pts, offs
    scene.map_types = np.array([PolylineType.LANE_SURFACE_STREET, PolylineType.STOP_SIGN,
                                PolylineType.CROSSWALK], np.int8)
    scene.map_ids = np.arange(3)
    s = build_samples(scene, SampleConfig(max_points=20, max_polylines=768, map_selection="split"))[0][0]
    # raw lane points are 10 m apart (> 1 m): each is its own piece; all 61 + stop sign + far crosswalk
    assert s.map_types.shape[0] == 63 and PolylineType.CROSSWALK in s.map_types.tolist()
    s = build_samples(scene, SampleConfig(max_points=20, max_polylines=5, map_selection="split"))[0][0]
    # the 5 nearest to the point 30 m ahead (x = -150): lane points -150, the stop sign (-150, 3),
    # -160 and -140, then of the tie -170 / -130 the first in map order
    np.testing.assert_allclose(np.sort(s.map_points[:, 0] - 30.0), [-20, -10, 0, 0, 10], atol=1e-3)


def test_types_unitraj_does_not_know_are_left_out():
    scene = straight_scene()
    scene.map_types = np.array([PolylineType.LANE_UNDEFINED, PolylineType.STOP_SIGN], np.int8)
    for sel in ("box", "split"):
        s = build_samples(scene, SampleConfig(map_selection=sel))[0][0]
        assert s.map_types.tolist() == [PolylineType.STOP_SIGN]
    s = build_samples(scene, SampleConfig(map_selection="resample"))[0][0]
    assert PolylineType.LANE_UNDEFINED in s.map_types.tolist()


def test_unknown_rule_names_the_key():
    with pytest.raises(ValueError, match="agent_filter"):
        SampleConfig(agent_filter="nearest")
    with pytest.raises(ValueError, match="map_selection"):
        SampleConfig.from_dict({**SampleConfig().to_dict(), "map_selection": "boxes"})


def test_pedestrians_need_no_motion():
    scene = straight_scene()
    scene.to_predict[:] = False
    cfg = dataclasses.replace(SampleConfig(), object_types=("PEDESTRIAN",))
    assert scene.object_type[1] == ObjectType.PEDESTRIAN
    assert [s.track_id for s in build_samples(scene, cfg)[0]] == ["ped"]


def test_cache_of_another_rule_is_refused(tmp_path):
    """Training's cache check sees the new keys: a cache built with our map rule is refused for UniTraj's."""
    from data_prep.pipeline import run_pipeline
    from data_prep.synthetic import SyntheticSource
    from unitraj_awta.data.cache import CacheError, CacheReader

    built = SampleConfig(max_polylines=64, map_selection="resample")
    run_pipeline(SyntheticSource(2), tmp_path / "c", built, progress=False)
    assert len(CacheReader(tmp_path / "c", expected_config=built)) > 0
    with pytest.raises(CacheError, match="map_selection"):
        CacheReader(tmp_path / "c", expected_config=dataclasses.replace(built, map_selection="box"))
    old = {k: v for k, v in built.to_dict().items() if k not in ("agent_filter", "map_selection", "break_distance")}
    with pytest.raises(CacheError, match="agent_filter"):  # a cache from before these keys existed
        CacheReader(tmp_path / "c", expected_config=old)
