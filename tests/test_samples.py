"""Scene -> samples -> features: every channel on a hand-made scene, invariances, drops."""

import dataclasses

import numpy as np
import pytest

from tests.helpers.known_scenes import straight_scene, transform_scene
from unitraj_awta.data.features import FeatureConfig, agent_features, map_features
from unitraj_awta.data.map_segments import resample_polylines
from unitraj_awta.data.samples import SampleConfig, build_samples
from unitraj_awta.geometry import to_world
from unitraj_awta.scene import ObjectType, PolylineType, SceneError

CFG = SampleConfig(max_agents=8, max_polylines=64, max_points=20, map_range=100.0)
RESAMPLE = dataclasses.replace(CFG, map_selection="resample")  # ours: 0.5 m resampling, cut segments


def test_agent_frame_targets_and_context_order():
    samples, report = build_samples(straight_scene(), CFG)
    assert report.samples == 1 and len(samples) == 1
    s = samples[0]
    # agent 0 at the current frame (20) is at x = -200 + 10 * 2.0 = -180
    np.testing.assert_allclose(s.origin, [-180.0, 0.0, 0.0], atol=1e-5)
    # history: 21 frames ending at the origin, 1 m apart
    np.testing.assert_allclose(s.agent_states[0, :, 0], np.arange(-20, 1) * 1.0, atol=1e-4)
    np.testing.assert_allclose(s.agent_states[0, :, 2], 0.0, atol=1e-6)  # z relative to the agent
    np.testing.assert_allclose(s.agent_states[0, :, 3:6], [[4.5, 2.0, 1.6]] * 21)
    # future: 60 frames, x = 1..60, vx = 10
    np.testing.assert_allclose(s.target[:, 0], np.arange(1, 61) * 1.0, atol=1e-4)
    np.testing.assert_allclose(s.target[:, 2], 10.0)
    assert s.target_mask.all()
    # context: predicted agent first, then nearest at the current frame (ego 20 m behind, ped far)
    assert list(s.agent_type) == [ObjectType.VEHICLE, ObjectType.VEHICLE, ObjectType.PEDESTRIAN]
    assert list(s.agent_is_sdc) == [False, True, False]
    np.testing.assert_allclose(s.agent_states[1, -1, 0:2], [-20.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(s.agent_states[2, -1, 0:2], [185.0, 5.0], atol=1e-4)
    assert s.trajectory_type == 1  # straight
    assert s.kalman_difficulty < 1.0  # constant velocity is what a CV Kalman filter predicts


def test_agent_feature_channels():
    s = build_samples(straight_scene(), CFG)[0][0]
    f = agent_features(s.agent_states, s.agent_valid, s.agent_type, s.agent_is_sdc,
                       FeatureConfig(mask_z=False, mask_size=False))
    assert f.shape == (3, 21, 39)
    np.testing.assert_allclose(f[0, :, 0], np.arange(-20, 1), atol=1e-4)
    np.testing.assert_allclose(f[0, 0, 3:6], [4.5, 2.0, 1.6])
    assert f[0, 0, 6:11].tolist() == [1, 0, 0, 1, 0]       # vehicle, is target
    assert f[1, 0, 6:11].tolist() == [1, 0, 0, 0, 1]       # vehicle, SDC
    assert f[2, 0, 6:11].tolist() == [0, 1, 0, 0, 0]       # pedestrian
    np.testing.assert_array_equal(f[0, :, 11:32], np.eye(21))  # one-hot frame index
    np.testing.assert_allclose(f[0, :, 32], np.arange(21) * 0.1, atol=1e-6)
    np.testing.assert_allclose(f[0, :, 33:35], [[0.0, 1.0]] * 21, atol=1e-6)  # sin, cos of relative heading
    np.testing.assert_allclose(f[0, :, 35:37], [[10.0, 0.0]] * 21, atol=1e-5)
    np.testing.assert_allclose(f[0, :, 37:39], 0.0, atol=1e-3)  # constant velocity: no acceleration
    masked = agent_features(s.agent_states, s.agent_valid, s.agent_type, s.agent_is_sdc, FeatureConfig())
    assert (masked[..., 2] == 0).all() and (masked[..., 3:6] == 0).all()
    np.testing.assert_array_equal(masked[..., 6:], f[..., 6:])  # masking touches only z and size


def test_acceleration_and_invalid_frames():
    states = np.zeros((1, 5, 9), np.float32)
    states[0, :, 7] = [1.0, 2.0, 3.0, 5.0, 5.0]
    valid = np.array([[True, True, True, False, True]])
    f = agent_features(states, valid, np.array([1]), np.array([False]))
    ax = f[0, :, 18 + 5 - 2]
    np.testing.assert_allclose(ax, [10.0, 10.0, 10.0, 0.0, 0.0], atol=1e-4)  # no difference across a gap
    assert (f[0, 3] == 0).all()  # invalid frame is all zero


def test_map_segments_and_features():
    s = build_samples(straight_scene(), RESAMPLE)[0][0]
    counts = np.diff(s.map_offsets)
    assert counts.max() <= 20 and (counts >= 1).all()
    types = set(s.map_types.tolist())
    assert types == {PolylineType.LANE_SURFACE_STREET, PolylineType.STOP_SIGN}
    feats, mask = map_features(s.map_points, s.map_offsets, s.map_types, FeatureConfig(mask_z=False))
    assert feats.shape[2] == 29 and mask.sum() == s.map_points.shape[0]
    lane = [i for i, t in enumerate(s.map_types) if t == PolylineType.LANE_SURFACE_STREET][0]
    n = counts[lane]
    pts = feats[lane, :n]
    np.testing.assert_allclose(np.diff(pts[:, 0]), 0.5, atol=1e-4)  # resampled at 0.5 m
    np.testing.assert_allclose(pts[:, 1], 0.0, atol=1e-5)
    np.testing.assert_allclose(pts[:, 2], -1.0, atol=1e-5)  # lane z 0.5 minus agent z 1.5, z kept
    np.testing.assert_allclose(pts[:, 3:6], [[1, 0, 0]] * n, atol=1e-5)  # unit direction along +x
    np.testing.assert_allclose(pts[1:, 6:9], pts[:-1, 0:3], atol=1e-6)  # previous point
    assert (pts[:, 9 + PolylineType.LANE_SURFACE_STREET] == 1).all() and pts[:, 9:].sum() == n
    stop = [i for i, t in enumerate(s.map_types) if t == PolylineType.STOP_SIGN][0]
    assert counts[stop] == 1
    np.testing.assert_allclose(feats[stop, 0, 0:2], [30.0, 3.0], atol=1e-4)
    np.testing.assert_allclose(feats[stop, 0, 3:6], 0.0)  # a single point has no direction
    # nearest segments to the point 30 m ahead were kept, all within map_range of the agent
    d = np.linalg.norm(s.map_points[:, :2], axis=1)
    assert d.min() < 1.0 and d.max() <= 100.0 + 10.0


def test_resample_keeps_endpoints_and_z():
    pts = np.array([[0, 0, 0], [1.2, 0, 1.2], [5, 5, 5], [5, 6, 5]], np.float32)
    offs = np.array([0, 2, 3, 4])
    out, new = resample_polylines(pts, offs, 0.5)
    first = out[new[0]:new[1]]
    # arc length is measured in 3D: 0.5 m steps along a 45° slope, then the endpoint
    np.testing.assert_allclose(first[:, 0], [0, 0.5, 1.0, 1.5, 1.2 * np.sqrt(2)] / np.sqrt(2), atol=1e-5)
    np.testing.assert_allclose(first[:, 2], first[:, 0], atol=1e-6)  # z interpolated
    assert new[2] - new[1] == 1 and new[3] - new[2] == 1  # single points stay single


@pytest.mark.parametrize("selection", ["box", "split", "resample"])
def test_rigid_motion_of_the_world_leaves_samples_unchanged(selection):
    # the box's edge half a metre from the lane's raw points, so float rounding cannot move one across it
    cfg = dataclasses.replace(CFG, map_selection=selection, center_offset=(30.5, 0.0))
    scene = straight_scene()
    a = build_samples(scene, cfg)[0][0]
    b = build_samples(transform_scene(scene, 1.1, (1234.5, -987.0)), cfg)[0][0]
    np.testing.assert_allclose(a.agent_states, b.agent_states, atol=2e-3)
    np.testing.assert_allclose(a.agent_future, b.agent_future, atol=2e-3)
    assert a.map_points.shape == b.map_points.shape
    np.testing.assert_allclose(a.map_points, b.map_points, atol=2e-3)
    np.testing.assert_allclose(to_world(a.target[:, :2], b.origin),
                               transform_scene(scene, 1.1, (1234.5, -987.0)).positions[0, 21:81, :2], atol=2e-3)


def test_drops_are_counted_not_raised():
    scene = straight_scene()
    scene.valid[0, 21:] = False  # no valid future
    samples, report = build_samples(scene, CFG)
    assert samples == [] and report.dropped["no_valid_future"] == 1
    scene = straight_scene()
    scene.valid[0, 20] = False  # predicted agent invalid at the current frame
    samples, report = build_samples(scene, CFG)
    assert samples == [] and report.dropped["invalid_at_current"] == 1


def test_empty_map_gives_samples_without_polylines():
    scene = straight_scene()
    scene.map_points = np.zeros((0, 3), np.float32)
    scene.map_offsets = np.zeros(1, np.int64)
    scene.map_types = np.zeros(0, np.int8)
    scene.map_ids = np.zeros(0, np.int64)
    s = build_samples(scene.validate(), CFG)[0][0]
    assert s.map_types.shape == (0,) and s.map_offsets.tolist() == [0]
    feats, mask = map_features(s.map_points, s.map_offsets, s.map_types)
    assert feats.shape[0] == 0 and mask.shape[0] == 0


def test_nan_position_in_valid_frame_is_a_clear_error():
    scene = straight_scene()
    scene.positions[1, 3, 0] = np.nan
    with pytest.raises(SceneError, match=r"track 'ped'.*positions.*frame 3"):
        scene.validate()
    scene.valid[1, 3] = False  # NaN in an invalid frame is fine
    scene.validate()


def test_filter_used_when_scene_has_no_list():
    scene = straight_scene()
    scene.to_predict[:] = False
    samples, _ = build_samples(scene, CFG)
    # both vehicles move >= 2 m; the pedestrian is filtered by object type (VEHICLE only)
    assert sorted(s.track_id for s in samples) == ["car", "ego"]
    samples, _ = build_samples(scene, SampleConfig(**{**CFG.to_dict(), "object_types": ("PEDESTRIAN",),
                                                      "center_offset": (30.0, 0.0)}))
    assert [s.track_id for s in samples] == ["ped"]


def test_current_frame_from_config_and_padding_before_the_scene():
    s = build_samples(straight_scene(), SampleConfig(**{**CFG.to_dict(), "current_frame": 5,
                                                         "center_offset": (30.0, 0.0)}))[0][0]
    assert s.agent_valid[0].tolist() == [False] * 15 + [True] * 6
    assert (s.agent_states[0, :15] == 0).all()
