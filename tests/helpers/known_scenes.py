"""Hand-made scenes with known values, shared by the data tests."""

from __future__ import annotations

import numpy as np

from unitraj_awta.geometry import wrap_angle
from unitraj_awta.scene import ObjectType, PolylineType, Scene, SignalState, TrackRole, polylines_to_arrays

P = PolylineType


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
    head = wrap_angle(scene.headings + yaw)
    out = Scene(**{**scene.__dict__})
    out.positions = np.where(scene.valid[..., None], pos, 0).astype(np.float32)
    out.velocities = np.where(scene.valid[..., None], vel, 0).astype(np.float32)
    out.headings = np.where(scene.valid, head, 0).astype(np.float32)
    out.map_points = mp.astype(np.float32)
    return out


def _arc(center, radius, a0, a1, n, z=0.0):
    a = np.linspace(a0, a1, n)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a), np.full(n, z)], 1)


def hand_made_scene(scenario_id: str = "hand-made-0", nan_track: int | None = None) -> Scene:
    """5 tracks x 110 frames (current 49) and one map polyline of most kinds.

    Track "100" is the SDC; roles focal / scored / unscored / fragment / unscored; partial validity.
    `nan_track`: put a NaN x position in a valid frame (30) of that track.
    """
    T, A = 110, 5
    t = np.arange(T) * 0.1
    pos = np.zeros((A, T, 3), np.float32)
    vel = np.zeros((A, T, 2), np.float32)
    head = np.zeros((A, T), np.float32)
    size = np.zeros((A, T, 3), np.float32)
    valid = np.ones((A, T), bool)
    valid[2, :20] = False        # appears late
    valid[3, 60:] = False        # a fragment that disappears
    valid[4, 40:45] = False      # a gap
    speeds = np.array([10.0, 6.0, 1.4, 4.0, 8.0])
    yaws = np.array([0.3, -1.2, 2.0, 0.0, np.pi / 2])
    dims = np.array([[4.6, 1.9, 1.6], [4.2, 1.8, 1.5], [0.6, 0.6, 1.8], [1.9, 0.7, 1.7], [5.0, 2.1, 2.0]])
    for i in range(A):
        d = np.array([np.cos(yaws[i]), np.sin(yaws[i])])
        pos[i, :, :2] = np.array([10.0 * i - 20.0, 3.0 * i + 5.0]) + speeds[i] * t[:, None] * d
        pos[i, :, 2] = 1.5 + 0.01 * i
        vel[i] = speeds[i] * d
        head[i] = yaws[i]
        size[i] = dims[i]
    for arr in (pos, vel, head, size):
        arr[~valid] = 0
    if nan_track is not None:
        pos[nan_track, 30, 0] = np.nan

    lane_straight = np.stack([np.linspace(0, 40, 9), np.full(9, 2.0), np.linspace(1.0, 1.4, 9)], 1)
    lane_curve = _arc((0.0, 30.0), 25.0, -np.pi / 2, 0.0, 16, z=1.2)
    bike = np.stack([np.linspace(0, 30, 4), np.full(4, -3.0), np.full(4, 1.1)], 1)
    line = np.stack([np.linspace(0, 40, 5), np.full(5, 3.75), np.full(5, 1.0)], 1)
    edge = np.stack([np.linspace(0, 40, 3), np.full(3, -6.0), np.full(3, 1.0)], 1)
    stop = np.array([[40.0, 0.0, 1.0]])
    crosswalk = np.array([[42, -4, 1], [46, -4, 1], [46, 8, 1.1], [42, 8, 1.1], [42, -4, 1]], float)
    bump = np.array([[20, -2, 1], [21, -2, 1], [21, 6, 1], [20, 6, 1], [20, -2, 1]], float)
    driveway = np.array([[10, 8, 1], [14, 8, 1], [13, 14, 1], [10, 8, 1]], float)
    area = np.array([[-5, -8, 1], [50, -8, 1], [50, 12, 1], [25, 20, 1], [-5, 12, 1], [-5, -8, 1]], float)
    polylines = [lane_straight, lane_curve, bike, line, edge, stop, crosswalk, bump, driveway, area]
    types = [P.LANE_SURFACE_STREET, P.LANE_FREEWAY, P.LANE_BIKE, P.ROAD_LINE_BROKEN_SINGLE_WHITE,
             P.ROAD_EDGE_MEDIAN, P.STOP_SIGN, P.CROSSWALK, P.SPEED_BUMP, P.DRIVEWAY, P.DRIVABLE_AREA]
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in polylines])]).astype(np.int64)
    signal_states = np.zeros((T, 2), np.int8)
    signal_states[:50, 0] = SignalState.GO
    signal_states[50:, 0] = SignalState.STOP
    signal_states[:, 1] = SignalState.ARROW_CAUTION
    return Scene(
        scenario_id=scenario_id, source="synthetic", timestamps=t, current_index=49,
        track_ids=np.array(["100", "101", "102", "103", "104"]),
        object_type=np.array([ObjectType.VEHICLE, ObjectType.VEHICLE, ObjectType.PEDESTRIAN,
                              ObjectType.CYCLIST, ObjectType.OTHER], np.int8),
        role=np.array([TrackRole.UNSCORED, TrackRole.FOCAL, TrackRole.SCORED, TrackRole.FRAGMENT,
                       TrackRole.UNSCORED], np.int8),
        is_sdc=np.array([True, False, False, False, False]),
        to_predict=np.array([False, True, True, False, False]),
        positions=pos, headings=head, velocities=vel, sizes=size, valid=valid,
        map_points=np.concatenate(polylines).astype(np.float32), map_offsets=offsets,
        map_types=np.array(types, np.int8), map_ids=np.arange(500, 500 + len(types), dtype=np.int64),
        signal_lane_ids=np.array([500, 501], np.int64), signal_states=signal_states,
        signal_points=np.array([[40, 2, 1.4], [25, 30, 1.2]], np.float32),
        objects_of_interest=np.array([False, True, False, False, True]),
        meta={"city": "nowhere"},
    )


# ----------------------------------------------------------------------------------------- WOMD
