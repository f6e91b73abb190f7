"""Hand-made scenes with known values, shared by the data tests."""

from __future__ import annotations

import numpy as np

from unitraj_awta.scene import ObjectType, PolylineType, Scene, TrackRole, polylines_to_arrays


def straight_scene(num_frames: int = 81, current: int = 20, speed: float = 10.0) -> Scene:
    """Agent 0 (vehicle, to predict) drives along +x at `speed` from x=-200 at frame 0, y=0;
    agent 1 (pedestrian) stands at (5, 5); agent 2 (vehicle, SDC) follows 20 m behind agent 0.
    Map: a lane along y=0 from x=-300 to 300 (raw points 10 m apart) and a stop sign at (-150, 3)."""
    F = num_frames
    t = np.arange(F) * 0.1
    pos = np.zeros((3, F, 3), np.float32)
    pos[0, :, 0] = -200 + speed * t
    pos[0, :, 2] = 1.5
    pos[1, :, :2] = (5.0, 5.0)
    pos[2, :, 0] = -220 + speed * t
    vel = np.zeros((3, F, 2), np.float32)
    vel[0, :, 0] = speed
    vel[2, :, 0] = speed
    sizes = np.zeros((3, F, 3), np.float32)
    sizes[0] = (4.5, 2.0, 1.6)
    sizes[1] = (0.5, 0.5, 1.8)
    sizes[2] = (4.0, 1.8, 1.5)
    lane = np.stack([np.arange(-300, 301, 10.0), np.zeros(61), np.full(61, 0.5)], -1)
    pts, offs = polylines_to_arrays([lane, np.array([[-150.0, 3.0, 0.0]])])
    return Scene(
        scenario_id="straight", source="test", timestamps=t.astype(np.float64), current_index=current,
        track_ids=np.array(["car", "ped", "ego"]),
        object_type=np.array([ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.VEHICLE], np.int8),
        role=np.array([TrackRole.FOCAL, TrackRole.UNSCORED, TrackRole.UNSCORED], np.int8),
        is_sdc=np.array([False, False, True]), to_predict=np.array([True, False, False]),
        positions=pos, headings=np.zeros((3, F), np.float32), velocities=vel, sizes=sizes,
        valid=np.ones((3, F), bool), map_points=pts, map_offsets=offs,
        map_types=np.array([PolylineType.LANE_SURFACE_STREET, PolylineType.STOP_SIGN], np.int8),
        map_ids=np.array([7, 8]),
    ).validate()


def transform_scene(scene: Scene, yaw: float, shift: tuple[float, float]) -> Scene:
    """The same scene rotated by `yaw` and translated by `shift` in the world."""
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s], [s, c]], np.float64)
    pos = scene.positions.astype(np.float64).copy()
    pos[..., :2] = pos[..., :2] @ R.T + np.asarray(shift)
    mp = scene.map_points.astype(np.float64).copy()
    mp[:, :2] = mp[:, :2] @ R.T + np.asarray(shift)
    vel = scene.velocities.astype(np.float64) @ R.T
    head = (scene.headings + yaw + np.pi) % (2 * np.pi) - np.pi
    out = Scene(**{**scene.__dict__})
    out.positions = np.where(scene.valid[..., None], pos, 0).astype(np.float32)
    out.velocities = np.where(scene.valid[..., None], vel, 0).astype(np.float32)
    out.headings = np.where(scene.valid, head, 0).astype(np.float32)
    out.map_points = mp.astype(np.float32)
    return out
