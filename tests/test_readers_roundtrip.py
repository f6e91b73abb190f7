"""Writers round trip: Scene -> AV2 parquet + map JSON / WOMD TFRecord -> reader -> Scene.

`hand_made_scene` (tests/helpers/known_scenes.py) is also used by the other reader tests. The same checks run on
`data_prep.synthetic`'s scenes too.
"""

from __future__ import annotations

import numpy as np

from data_prep.synthetic import generate_scene
from tests.helpers.known_scenes import hand_made_scene
from unitraj_awta.scene import LANE_TYPES, ObjectType, PolylineType, Scene, TrackRole

P = PolylineType


def check_womd_round_trip(scene: Scene, back: Scene) -> None:
    """Everything but drivable areas survives WOMD exactly; roles become SCORED (to predict) / UNSCORED."""
    from data_prep.writers import womd_track_ids

    assert back.source == "womd" and back.scenario_id == scene.scenario_id
    assert back.current_index == scene.current_index
    np.testing.assert_array_equal(back.timestamps, scene.timestamps)
    np.testing.assert_array_equal(back.track_ids, womd_track_ids(scene).astype(str))
    for name in ("object_type", "is_sdc", "to_predict", "valid"):
        np.testing.assert_array_equal(getattr(back, name), getattr(scene, name), err_msg=name)
    for name in ("positions", "headings", "velocities", "sizes"):
        np.testing.assert_array_equal(getattr(back, name)[scene.valid], getattr(scene, name)[scene.valid],
                                      err_msg=name)
        assert not getattr(back, name)[~scene.valid].any(), f"{name}: invalid frames must hold zeros"
    assert back.positions.dtype == np.float32 and back.valid.dtype == np.bool_
    np.testing.assert_array_equal(back.role, np.where(scene.to_predict, TrackRole.SCORED, TrackRole.UNSCORED))
    if scene.objects_of_interest is not None:
        np.testing.assert_array_equal(back.objects_of_interest, scene.objects_of_interest)
    keep = [i for i in range(scene.num_polylines)
            if scene.map_types[i] != P.DRIVABLE_AREA and len(scene.polyline(i)) > 0]
    np.testing.assert_array_equal(back.map_types, scene.map_types[keep])
    np.testing.assert_array_equal(back.map_ids, scene.map_ids[keep])
    for j, i in enumerate(keep):
        original = scene.polyline(i)
        if scene.map_types[i] == P.STOP_SIGN:
            original = original[:1]
        np.testing.assert_array_equal(back.polyline(j), original, err_msg=f"polyline {i}")
    if scene.signal_states is not None and len(scene.signal_lane_ids):
        order = np.argsort(scene.signal_lane_ids)
        np.testing.assert_array_equal(back.signal_lane_ids, scene.signal_lane_ids[order])
        np.testing.assert_array_equal(back.signal_states, scene.signal_states[:, order])
        np.testing.assert_array_equal(back.signal_points, scene.signal_points[order])


def _womd_round_trip(scenes, tmp_path):
    from data_prep.womd import WomdSource
    from data_prep.writers import write_womd_tfrecord

    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "scenes.tfrecord"
    offsets = write_womd_tfrecord(path, scenes)
    source = WomdSource(path)
    items = source.work_items()
    assert items == [f"{path}#{o}" for o in offsets]
    for scene, item in zip(scenes, items, strict=True):
        (back,) = list(source.read(item))
        assert isinstance(back, Scene), back
        check_womd_round_trip(scene, back)


def test_womd_round_trip_hand_made(tmp_path):
    scenes = [hand_made_scene("a"), hand_made_scene("b")]
    _womd_round_trip(scenes, tmp_path)
    assert len(set(scenes[0].map_types.tolist())) == 10  # ten kinds, each checked above


def test_womd_round_trip_non_integer_track_ids(tmp_path):
    from data_prep.writers import womd_track_ids

    scene = hand_made_scene()
    scene.track_ids = np.array(["ego", "a", "b", "c", "d"])
    np.testing.assert_array_equal(womd_track_ids(scene), np.arange(5))
    _womd_round_trip([scene], tmp_path)


# ------------------------------------------------------------------------------------------ AV2

def _distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """[n] distance from each point to the nearest segment of polyline [m, 3]."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    nearest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - nearest, axis=-1).min(1)


def check_av2_round_trip(scene: Scene, back: Scene, *, lane_tolerance: float = 0.1) -> None:
    """AV2 keeps 2D tracks (z=0, default sizes, SDC renamed "AV"), roles and types; lanes come back
    as av2's centerline (within `lane_tolerance` m of ours) + two NONE boundaries; crosswalks as
    quadrilaterals, drivable areas exactly; other map kinds are not in AV2."""
    from data_prep.av2 import DEFAULT_SIZES, OTHER_SIZE, boundary_ids
    from data_prep.writers import _AV2_OBJECT_TYPES, _quadrilateral, _unique_ids, av2_track_ids

    assert back.source == "av2" and back.scenario_id == scene.scenario_id
    np.testing.assert_allclose(back.timestamps, scene.timestamps - scene.timestamps[0], atol=1e-6)
    ids = av2_track_ids(scene)
    kept = np.flatnonzero(scene.valid.any(1))
    order = kept[np.argsort(ids[kept])]
    np.testing.assert_array_equal(back.track_ids, ids[order])
    np.testing.assert_array_equal(back.valid, scene.valid[order])
    v = back.valid
    np.testing.assert_array_equal(back.positions[..., :2][v], scene.positions[order, :, :2][v])
    np.testing.assert_array_equal(back.headings[v], scene.headings[order][v])
    np.testing.assert_array_equal(back.velocities[v], scene.velocities[order][v])
    assert not back.positions[..., 2].any()
    assert not back.headings[~v].any() and not back.velocities[~v].any() and not back.positions[~v].any()
    np.testing.assert_array_equal(back.role, scene.role[order])
    expect_type = np.where(np.isin(scene.object_type, [1, 2, 3]), scene.object_type, ObjectType.OTHER)
    np.testing.assert_array_equal(back.object_type, expect_type[order])
    np.testing.assert_array_equal(back.is_sdc, scene.is_sdc[order])
    np.testing.assert_array_equal(back.to_predict, np.isin(scene.role[order], [TrackRole.FOCAL, TrackRole.SCORED]))
    for j, i in enumerate(order):
        dims = DEFAULT_SIZES.get(_AV2_OBJECT_TYPES[ObjectType(int(scene.object_type[i]))], OTHER_SIZE)
        np.testing.assert_allclose(back.sizes[j][back.valid[j]], np.broadcast_to(dims, (back.valid[j].sum(), 3)))
        assert not back.sizes[j][~back.valid[j]].any()

    by_id = {int(m): k for k, m in enumerate(back.map_ids)}
    ids_out = _unique_ids(scene)
    expected_count = 0
    for i in range(scene.num_polylines):
        ptype, pts, pid = int(scene.map_types[i]), scene.polyline(i).astype(np.float64), int(ids_out[i])
        if ptype in LANE_TYPES and len(pts) >= 2:
            k = by_id[pid]
            assert back.map_types[k] == (P.LANE_BIKE if ptype == P.LANE_BIKE else P.LANE_SURFACE_STREET)
            center = back.polyline(k).astype(np.float64)
            assert _distance_to_polyline(center, pts).max() < lane_tolerance
            np.testing.assert_allclose(center[[0, -1]], pts[[0, -1]], atol=lane_tolerance)
            left, right = boundary_ids(np.array([pid]))
            assert back.map_types[by_id[int(left[0])]] == P.ROAD_LINE_UNKNOWN
            assert back.map_types[by_id[int(right[0])]] == P.ROAD_LINE_UNKNOWN
            expected_count += 3
        elif ptype == P.CROSSWALK and len(pts) >= 3:
            k = by_id[pid]
            q = _quadrilateral(pts)
            np.testing.assert_allclose(back.polyline(k), np.concatenate([q, q[:1]]), atol=1e-4)
            assert back.map_types[k] == P.CROSSWALK
            expected_count += 1
        elif ptype == P.DRIVABLE_AREA and len(pts) >= 3:
            k = by_id[pid]
            closed = pts if np.array_equal(pts[0], pts[-1]) else np.concatenate([pts, pts[:1]])
            np.testing.assert_allclose(back.polyline(k), closed, atol=1e-4)
            assert back.map_types[k] == P.DRIVABLE_AREA
            expected_count += 1
    assert back.num_polylines == expected_count


def _av2_round_trip(scene, tmp_path):
    from data_prep.av2 import Av2Source
    from data_prep.writers import write_av2_scenario

    out = write_av2_scenario(scene, tmp_path / "av2")
    source = Av2Source(tmp_path / "av2")
    assert source.work_items() == [str(out)]
    (back,) = list(source.read(str(out)))
    assert isinstance(back, Scene), back
    check_av2_round_trip(scene, back)
    return back


def test_av2_round_trip_hand_made(tmp_path):
    scene = hand_made_scene()
    back = _av2_round_trip(scene, tmp_path)
    assert back.current_index == 49
    assert back.track_ids[back.is_sdc].tolist() == ["AV"]
    assert back.meta["city"] == "nowhere"
    # lanes (3 -> 9 polylines with boundaries), 1 crosswalk, 1 drivable area; the rest has no AV2 form
    assert back.num_polylines == 11
    assert (back.map_types == P.LANE_SURFACE_STREET).sum() == 2 and (back.map_types == P.LANE_BIKE).sum() == 1


def test_av2_writer_is_read_by_av2_itself(tmp_path):
    """The files are real AV2: av2's own loaders read them back with our values."""
    from pathlib import Path

    from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet
    from av2.map.map_api import ArgoverseStaticMap

    from data_prep.writers import write_av2_scenario

    scene = hand_made_scene("x1")
    out = Path(write_av2_scenario(scene, tmp_path))
    scenario = load_argoverse_scenario_parquet(out / "scenario_x1.parquet")
    assert scenario.focal_track_id == "101" and scenario.city_name == "nowhere"
    assert len(scenario.timestamps_ns) == 110
    track = {t.track_id: t for t in scenario.tracks}["103"]
    assert [s.timestep for s in track.object_states] == list(range(60))
    assert track.object_states[0].observed and not track.object_states[55].observed
    static_map = ArgoverseStaticMap.from_json(out / "log_map_archive_x1.json")
    assert sorted(static_map.vector_lane_segments) == [500, 501, 502]
    assert static_map.vector_lane_segments[502].lane_type.value == "BIKE"
    assert len(static_map.vector_pedestrian_crossings) == 1 and len(static_map.vector_drivable_areas) == 1


def test_quadrilateral_of_a_general_polygon_is_its_oriented_box():
    from data_prep.writers import _quadrilateral

    rot = np.array([[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]])
    corners = np.array([[0, 0], [6, 0], [6, 3], [0, 3]], float) @ rot.T
    hexagon = np.concatenate([corners, (corners[[1]] + corners[[2]]) / 2, (corners[[3]] + corners[[0]]) / 2])
    q = _quadrilateral(np.concatenate([hexagon, np.zeros((6, 1))], 1))
    # same 4 corners (in some order), as the box of a rectangle is the rectangle
    d = np.linalg.norm(q[:, None, :2] - corners[None], axis=-1)
    assert d.min(1).max() < 1e-9 and d.min(0).max() < 1e-9


# -------------------------------------------------------------------------------- synthetic scenes

def test_round_trip_synthetic_scenes(tmp_path):
    rng = np.random.default_rng(0)
    for index in range(3):
        scene = generate_scene(rng, index)
        _womd_round_trip([scene], tmp_path / f"w{index}")
        if scene.valid.any():
            _av2_round_trip(scene, tmp_path / f"a{index}")
