"""`Scene` -> agent-centric samples, following UniTraj's protocol (docs/method.md §8) with its bugs fixed.

One sample per agent to predict: its window of `past_len` frames (incl. the current one) and
`future_len` frames, the nearest context agents, and the nearest map segments, all in the agent's
frame (origin at its current position, x along its heading). Samples hold compact base quantities
(positions, sizes, headings, velocities, raw map points); `features.py` expands them into the 39 / 29
model features at load time, so the cache stores what is valid and nothing that can be derived.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import numpy as np

from unitraj_awta.data.labels import classify_trajectory, kalman_difficulty
from unitraj_awta.data.map_segments import MapSegments, gather_segments, map_to_agent_frame
from unitraj_awta.data.map_selection import MAP_SELECTIONS, select_maps
from unitraj_awta.geometry import last_valid_index, rotate_into_frame, wrap_angle
from unitraj_awta.scene import ObjectType, Scene

AGENT_FILTERS = ("unitraj", "window")

#: agent_states channels
AGENT_STATE_CHANNELS = ("x", "y", "z", "length", "width", "height", "heading", "vx", "vy")


@dataclass(frozen=True)
class SampleConfig:
    """What shapes a sample. Stored in the cache manifest; a cache built with another one is refused."""

    past_len: int = 21
    future_len: int = 60
    #: current frame index in the scene's frames; None = the dataset's own (`Scene.current_index`)
    current_frame: int | None = None
    max_agents: int = 32
    max_polylines: int = 384
    max_points: int = 30
    point_spacing: float = 0.5
    map_range: float = 100.0
    center_offset: tuple[float, float] = (30.0, 0.0)
    object_types: tuple[str, ...] = ("VEHICLE",)
    #: selection filter used when a scene has no to-predict list: "unitraj" reads whole-scene values
    #: (valid frames / scene frames, path length over all valid frames), "window" the past + future window
    agent_filter: str = "unitraj"
    min_valid_ratio: float = 0.5
    min_vehicle_motion: float = 2.0
    #: map rule (`map_selection.py`): "box" UniTraj's Wayformer, "split" UniTraj's MTR, "resample" ours
    map_selection: str = "box"
    #: "split": a gap longer than this between consecutive points starts a new polyline
    break_distance: float = 1.0

    def __post_init__(self) -> None:
        if self.agent_filter not in AGENT_FILTERS:
            raise ValueError(f"sample config key 'agent_filter': {self.agent_filter!r} is not one of {AGENT_FILTERS}")
        if self.map_selection not in MAP_SELECTIONS:
            raise ValueError(f"sample config key 'map_selection': {self.map_selection!r} is not one of "
                             f"{MAP_SELECTIONS}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["center_offset"] = list(self.center_offset)
        d["object_types"] = list(self.object_types)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> SampleConfig:
        d = dict(d)
        if "center_offset" in d:
            d["center_offset"] = tuple(float(v) for v in d["center_offset"])
        if "object_types" in d:
            d["object_types"] = tuple(d["object_types"])
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown sample config keys: {sorted(unknown)}")
        return cls(**d)


class _LazyMapPoints:
    """Descriptor of `Sample.map_points`: the stored array, else the sample's pieces of its scene map
    in its frame (`map_to_agent_frame`, as the cache rebuilds them)."""

    def __get__(self, obj, objtype=None):
        if obj is None:
            return None  # the field's default
        value = obj.__dict__.get("_map_points")
        if value is None and obj.map_source is not None and obj.map_index is not None:
            src = obj.map_source
            point_idx, _ = gather_segments(src.offsets, np.asarray(obj.map_index, np.int64))
            value = map_to_agent_frame(src.points[point_idx], src.center, obj.origin, obj.origin_z)
            obj.__dict__["_map_points"] = value
        return value

    def __set__(self, obj, value) -> None:
        obj.__dict__["_map_points"] = value


@dataclass
class Sample:
    """One agent-centric sample (N agents, agent 0 = the predicted one; M map segments).

    agent_states: [N, Tp, 9] float32 (`AGENT_STATE_CHANNELS`), zero where invalid.
    agent_valid: [N, Tp] bool. agent_type: [N] int8. agent_is_sdc: [N] bool.
    agent_future: [N, T, 4] float32 x, y, vx, vy; agent_future_valid: [N, T] bool.
    map_points: [Q, 3] float32, segments concatenated; map_offsets: [M + 1] int64; map_types: [M] int8.
    origin: [3] float64 world x, y, heading of the agent frame.
    """

    scenario_id: str
    track_id: str
    origin: np.ndarray
    agent_states: np.ndarray
    agent_valid: np.ndarray
    agent_type: np.ndarray
    agent_is_sdc: np.ndarray
    agent_future: np.ndarray
    agent_future_valid: np.ndarray
    map_offsets: np.ndarray
    map_types: np.ndarray
    object_type: int
    trajectory_type: int
    kalman_difficulty: float
    mode_label: int = -1
    #: z of the agent frame's origin (the frame's x, y, heading are `origin`)
    origin_z: float = 0.0
    #: the scene's map segments and which of them (in order) this sample keeps; the cache stores
    #: the segments once per scene and `map_index` per sample
    map_source: MapSegments | None = None
    map_index: np.ndarray | None = None
    #: [Q, 3] agent-frame map points; when not given, computed from `map_source` on first use (the
    #: cache stores the scene's map once, so building a cache never needs them)
    map_points: np.ndarray | None = _LazyMapPoints()  # type: ignore[assignment]

    @property
    def target(self) -> np.ndarray:
        return self.agent_future[0]

    @property
    def target_mask(self) -> np.ndarray:
        return self.agent_future_valid[0]


@dataclass
class BuildReport:
    """Counts of what happened to a scene's candidate agents."""

    samples: int = 0
    dropped: Counter = field(default_factory=Counter)


# --------------------------------------------------------------------------------------------------
# agents


def _window(arr: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """arr: [A, T, ...] -> [A, len(frames), ...], zero for frames outside [0, T)."""
    T = arr.shape[1]
    inside = (frames >= 0) & (frames < T)
    out = np.zeros((arr.shape[0], frames.shape[0]) + arr.shape[2:], arr.dtype)
    out[:, inside] = arr[:, frames[inside]]
    return out


def path_length(scene: Scene) -> np.ndarray:
    """[A] planar path length over each track's valid frames, gaps bridged (ScenarioNet's
    `moving_distance`, which UniTraj's filter reads)."""
    track, _ = np.nonzero(scene.valid)
    xy = scene.positions[scene.valid][:, :2].astype(np.float64)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    same = track[1:] == track[:-1]
    return np.bincount(track[1:][same], weights=step[same], minlength=scene.num_tracks)


def filter_whole_scene(scene: Scene, cfg: SampleConfig, cur: int) -> np.ndarray:
    """UniTraj's filter (`trajectory_filter`) on whole-scene values: vehicle, pedestrian or cyclist;
    valid in at least `min_valid_ratio` of the scene's frames; a vehicle's path at least
    `min_vehicle_motion` metres long; valid at the current frame. [A] bool."""
    types_ok = np.isin(scene.object_type, [ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST])
    ratio = scene.valid.sum(1) / float(max(scene.num_frames, 1))
    moving = (scene.object_type != ObjectType.VEHICLE) | (path_length(scene) >= cfg.min_vehicle_motion)
    return types_ok & (ratio >= cfg.min_valid_ratio) & moving & scene.valid[:, cur]


def filter_window(scene: Scene, cfg: SampleConfig, cur: int) -> np.ndarray:
    """Our filter on the past + future window: the same thresholds on the window's frames and on the
    largest displacement from the current position. [A] bool."""
    T = scene.num_frames
    lo, hi = max(cur - cfg.past_len + 1, 0), min(cur + cfg.future_len + 1, T)
    window_valid = scene.valid[:, lo:hi]
    ratio = window_valid.sum(1) / float(cfg.past_len + cfg.future_len)
    types_ok = np.isin(scene.object_type, [ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST])
    xy = scene.positions[:, lo:hi, :2]
    disp = np.where(window_valid, np.linalg.norm(xy - scene.positions[:, cur:cur + 1, :2], axis=-1), 0.0)
    moving = (scene.object_type != ObjectType.VEHICLE) | (disp.max(1, initial=0.0) >= cfg.min_vehicle_motion)
    return types_ok & scene.valid[:, cur] & (ratio >= cfg.min_valid_ratio) & moving


AGENT_FILTER_RULES = {"unitraj": filter_whole_scene, "window": filter_window}


def select_agents_to_predict(scene: Scene, cfg: SampleConfig, cur: int, report: BuildReport) -> list[int]:
    """Indices of the tracks to forecast: the scene's own list if non-empty, else the filter
    `cfg.agent_filter`; then keep `cfg.object_types`. Agents invalid at the current frame are
    dropped and counted."""
    wanted = {int(ObjectType[name]) for name in cfg.object_types}
    if scene.to_predict.any():
        candidates = np.flatnonzero(scene.to_predict)
    else:
        candidates = np.flatnonzero(AGENT_FILTER_RULES[cfg.agent_filter](scene, cfg, cur))
    out = []
    for i in candidates:
        if int(scene.object_type[i]) not in wanted:
            if scene.to_predict[i]:  # a track the dataset asks to predict: say why it has no sample
                report.dropped[f"object_type_not_selected_{ObjectType(int(scene.object_type[i])).name}"] += 1
            continue
        if not scene.valid[i, cur]:
            report.dropped["invalid_at_current"] += 1
            continue
        out.append(int(i))
    return out


class _Windows(NamedTuple):
    """Every track of a scene over the frames of its samples (zero outside the scene): the past
    [A, Tp, ...] (incl. the current frame) and the future [A, T, ...]."""

    past_positions: np.ndarray
    past_headings: np.ndarray
    past_velocities: np.ndarray
    past_sizes: np.ndarray
    past_valid: np.ndarray
    future_positions: np.ndarray
    future_velocities: np.ndarray
    future_valid: np.ndarray

    @classmethod
    def of(cls, scene: Scene, past_frames: np.ndarray, future_frames: np.ndarray, future_valid: np.ndarray
           ) -> _Windows:
        def past(arr: np.ndarray) -> np.ndarray:
            return _window(arr, past_frames)

        return cls(past(scene.positions), past(scene.headings), past(scene.velocities), past(scene.sizes),
                   past(scene.valid), _window(scene.positions, future_frames),
                   _window(scene.velocities, future_frames), future_valid)


class _AgentFrame(NamedTuple):
    """The frame of one sample: its agent's position [3] float32 and heading at the current frame."""

    position: np.ndarray
    heading: float
    cos: float
    sin: float

    @classmethod
    def at(cls, scene: Scene, agent: int, cur: int) -> _AgentFrame:
        heading = float(scene.headings[agent, cur])
        position = np.array([float(v) for v in scene.positions[agent, cur]], np.float32)
        return cls(position, heading, np.cos(heading), np.sin(heading))

    def xy(self, world_xy: np.ndarray) -> np.ndarray:
        """World positions [..., 2] float32 -> agent frame."""
        return rotate_into_frame(world_xy - self.position[:2], self.cos, self.sin)

    def vector(self, world_vector: np.ndarray) -> np.ndarray:
        """World vectors (velocities) [..., 2] -> agent frame."""
        return rotate_into_frame(world_vector, self.cos, self.sin)


def _context_agents(scene: Scene, cur: int, agent: int, has_past: np.ndarray, max_agents: int) -> np.ndarray:
    """Indices [N] of a sample's agents: any valid past frame, nearest at the current frame first, the
    predicted agent first of all; at most `max_agents`."""
    cur_xy = scene.positions[:, cur, :2]
    dist = np.linalg.norm(cur_xy - cur_xy[agent], axis=-1)
    dist = np.where(scene.valid[:, cur], dist, 1e10)
    dist[agent] = -1.0
    order = np.argsort(dist, kind="stable")
    return order[has_past[order]][:max_agents]


def _past_states(win: _Windows, agents: np.ndarray, frame: _AgentFrame) -> tuple[np.ndarray, np.ndarray]:
    """(agent_states [N, Tp, 9] float32 in `frame`, zero where invalid; agent_valid [N, Tp])."""
    valid = win.past_valid[agents]
    states = np.zeros(valid.shape + (len(AGENT_STATE_CHANNELS),), np.float32)
    states[..., 0:2] = frame.xy(win.past_positions[agents, :, :2])
    states[..., 2] = win.past_positions[agents, :, 2] - float(frame.position[2])
    states[..., 3:6] = win.past_sizes[agents]
    states[..., 6] = wrap_angle(win.past_headings[agents] - frame.heading)
    states[..., 7:9] = frame.vector(win.past_velocities[agents])
    states[~valid] = 0.0
    return states, valid


def _future_states(win: _Windows, agents: np.ndarray, frame: _AgentFrame) -> tuple[np.ndarray, np.ndarray]:
    """(agent_future [N, T, 4] float32 x, y, vx, vy in `frame`, zero where invalid; its valid [N, T])."""
    valid = win.future_valid[agents]
    future = np.zeros(valid.shape + (4,), np.float32)
    future[..., 0:2] = frame.xy(win.future_positions[agents, :, :2])
    future[..., 2:4] = frame.vector(win.future_velocities[agents])
    future[~valid] = 0.0
    return future, valid


def _trajectory_type(scene: Scene, agent: int, cur: int, frame: _AgentFrame, states: np.ndarray,
                     future: np.ndarray, future_valid: np.ndarray) -> int:
    """WOMD's class of the predicted agent from its current state to its last valid future one."""
    last = int(last_valid_index(future_valid[0]))
    end = cur + 1 + last
    end_heading = float(wrap_angle(scene.headings[agent, end] - frame.heading)) if end < scene.num_frames else 0.0
    return int(classify_trajectory(np.zeros(2), 0.0, states[0, -1, 7:9], future[0, last, 0:2], end_heading,
                                   future[0, last, 2:4]))


def build_samples(scene: Scene, cfg: SampleConfig) -> tuple[list[Sample], BuildReport]:
    """All samples of one scene. Samples whose future has no valid step are dropped and counted.

    The map is selected once for all the scene's agents (`map_selection.select_maps`)."""
    report = BuildReport()
    cur = scene.current_index if cfg.current_frame is None else int(cfg.current_frame)
    if not 0 <= cur < scene.num_frames:
        report.dropped["current_frame_outside_scene"] += 1
        return [], report
    past_frames = np.arange(cur - cfg.past_len + 1, cur + 1)
    future_frames = np.arange(cur + 1, cur + 1 + cfg.future_len)
    future_valid = _window(scene.valid, future_frames)
    kept = []
    for a in select_agents_to_predict(scene, cfg, cur, report):
        if not future_valid[a].any():
            report.dropped["no_valid_future"] += 1
            continue
        kept.append(a)
    if not kept:
        return [], report
    win = _Windows.of(scene, past_frames, future_frames, future_valid)
    has_past = np.any(win.past_valid, axis=1)
    origins = np.array([[scene.positions[a, cur, 0], scene.positions[a, cur, 1], scene.headings[a, cur]]
                        for a in kept], np.float64)
    segments, map_choice = select_maps(scene, cfg, origins)

    samples = []
    for a, origin, map_index in zip(kept, origins, map_choice):
        frame = _AgentFrame.at(scene, a, cur)
        agents = _context_agents(scene, cur, a, has_past, cfg.max_agents)
        states, past_valid = _past_states(win, agents, frame)
        future, future_valid_n = _future_states(win, agents, frame)
        map_index = np.asarray(map_index, np.int64)
        map_offsets = np.concatenate([[0], np.cumsum(np.diff(segments.offsets)[map_index])]).astype(np.int64)
        samples.append(Sample(
            scenario_id=str(scene.scenario_id), track_id=str(scene.track_ids[a]),
            origin=origin,
            agent_states=states, agent_valid=past_valid, agent_type=scene.object_type[agents].astype(np.int8),
            agent_is_sdc=scene.is_sdc[agents].astype(bool), agent_future=future, agent_future_valid=future_valid_n,
            map_offsets=map_offsets, map_types=segments.types[map_index].astype(np.int8),
            object_type=int(scene.object_type[a]),
            trajectory_type=_trajectory_type(scene, a, cur, frame, states, future, future_valid_n),
            kalman_difficulty=kalman_difficulty(states[0, :, 0:2], past_valid[0], future[0, :, 0:2],
                                                future_valid_n[0]),
            mode_label=int(scene.mode_label[a]) if scene.mode_label is not None else -1,
            origin_z=float(frame.position[2]), map_source=segments, map_index=map_index.astype(np.int32),
        ))
    report.samples = len(samples)
    return samples, report
