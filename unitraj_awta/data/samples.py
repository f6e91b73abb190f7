"""`Scene` -> agent-centric samples, following UniTraj's protocol (SPEC §8) with its bugs fixed.

One sample per agent to predict: its window of `past_len` frames (incl. the current one) and
`future_len` frames, the nearest context agents, and the nearest map segments, all in the agent's
frame (origin at its current position, x along its heading). Samples hold compact base quantities
(positions, sizes, headings, velocities, raw map points); `features.py` expands them into the 39 / 29
model features at load time, so the cache stores what is valid and nothing that can be derived.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from unitraj_awta.data.labels import classify_trajectory, kalman_difficulty
from unitraj_awta.scene import ObjectType, Scene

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
    #: selection filter used when a scene has no to-predict list
    min_valid_ratio: float = 0.5
    min_vehicle_motion: float = 2.0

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
    map_points: np.ndarray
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
# map: resample every polyline once per scene, split into segments


@dataclass
class MapSegments:
    """Map segments of a scene, shared by all its samples (the cache stores them once per scene).

    points: [Q, 3] float32, x, y relative to `center` and absolute z (float32 keeps mm precision);
    offsets: [G + 1] int64; types: [G] int8; center: [2] float64 world x, y.
    """

    points: np.ndarray
    offsets: np.ndarray
    types: np.ndarray
    center: np.ndarray
    #: [G, 2] float64 bounding-circle centres (relative to `center`) and [G] radii, for a cheap
    #: per-sample pre-selection before the exact distances
    seg_centers: np.ndarray | None = None
    seg_radii: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.seg_centers is None:
            G = self.types.shape[0]
            xy = self.points[:, :2].astype(np.float64)
            if G:
                counts = np.diff(self.offsets)
                mid = np.add.reduceat(xy, self.offsets[:-1], axis=0) / counts[:, None]
                d = np.linalg.norm(xy - np.repeat(mid, counts, axis=0), axis=1)
                rad = np.maximum.reduceat(d, self.offsets[:-1])
            else:
                mid, rad = np.zeros((0, 2)), np.zeros(0)
            self.seg_centers, self.seg_radii = mid, rad


def map_to_agent_frame(points: np.ndarray, center: np.ndarray, origin: np.ndarray, origin_z: float
                       ) -> np.ndarray:
    """Scene-map points [Q, 3] (relative to `center`) -> [Q, 3] float32 in the agent frame.

    The one place this transform is computed, so the cache can store a scene's map once and rebuild
    every sample's map bit-identically at load time.
    """
    c, s = np.cos(origin[2]), np.sin(origin[2])
    dx = points[:, 0].astype(np.float64) + (center[0] - origin[0])
    dy = points[:, 1].astype(np.float64) + (center[1] - origin[1])
    out = np.empty(points.shape, np.float32)
    out[:, 0] = c * dx + s * dy
    out[:, 1] = -s * dx + c * dy
    out[:, 2] = points[:, 2].astype(np.float64) - origin_z
    return out


def gather_segments(offsets: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Point indices of the segments `index` (in that order) and their new offsets [len(index) + 1]."""
    counts = (offsets[1:] - offsets[:-1])[index]
    new_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    starts = np.repeat(offsets[:-1][index] - new_offsets[:-1], counts)
    return starts + np.arange(new_offsets[-1]), new_offsets


def resample_polylines(points: np.ndarray, offsets: np.ndarray, spacing: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Resample each polyline at `spacing` metres along its arc (endpoints kept), vectorised.

    points: [P, 3], offsets: [L + 1]. Returns (new_points [Q, 3], new_offsets [L + 1]).
    Single-point polylines (stop signs) stay one point; z is interpolated, not dropped.
    """
    L = offsets.shape[0] - 1
    if L == 0 or points.shape[0] == 0:
        return np.zeros((0, 3), np.float32), np.zeros(L + 1, np.int64)
    pts = points.astype(np.float64)
    counts = np.diff(offsets)
    poly_of_point = np.repeat(np.arange(L), counts)
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    same = poly_of_point[1:] == poly_of_point[:-1]
    # links between polylines get a length that no query lands inside
    link = np.where(same, step, spacing * 4.0 + 1.0)
    gs = np.concatenate([[0.0], np.cumsum(link)])
    start = gs[offsets[:-1]]
    length = np.where(counts > 0, gs[np.maximum(offsets[1:] - 1, 0)] - start, 0.0)
    n_regular = np.floor(length / spacing + 1e-9).astype(np.int64) + 1
    has_tail = (length - (n_regular - 1) * spacing) > 1e-6
    n_out = np.where(counts > 0, n_regular + has_tail, 0)
    new_offsets = np.concatenate([[0], np.cumsum(n_out)]).astype(np.int64)
    poly_of_q = np.repeat(np.arange(L), n_out)
    k = np.arange(new_offsets[-1]) - new_offsets[poly_of_q]
    s_local = np.minimum(k * spacing, length[poly_of_q])
    q = start[poly_of_q] + s_local
    j = np.clip(np.searchsorted(gs, q, side="right") - 1, 0, max(pts.shape[0] - 2, 0))
    if pts.shape[0] == 1:
        return pts.astype(np.float32).repeat(new_offsets[-1], 0), new_offsets
    # never interpolate across into the next polyline
    last_idx = offsets[1:][poly_of_q] - 1
    j = np.minimum(j, np.maximum(last_idx - 1, offsets[:-1][poly_of_q]))
    single = counts[poly_of_q] == 1
    denom = np.maximum(gs[j + 1] - gs[j], 1e-9)
    t = np.clip((q - gs[j]) / denom, 0.0, 1.0)[:, None]
    out = pts[j] * (1 - t) + pts[np.minimum(j + 1, pts.shape[0] - 1)] * t
    out[single] = pts[offsets[:-1][poly_of_q[single]]]
    return out.astype(np.float32), new_offsets


def build_map_segments(scene: Scene, cfg: SampleConfig) -> MapSegments:
    """Resample the scene's polylines and cut them into segments of at most `cfg.max_points` points."""
    pts, offs = resample_polylines(scene.map_points, scene.map_offsets, cfg.point_spacing)
    counts = np.diff(offs)
    n_seg = -(-counts // cfg.max_points)  # ceil
    seg_poly = np.repeat(np.arange(counts.shape[0]), n_seg)
    seg_first = np.concatenate([[0], np.cumsum(n_seg)])[:-1]
    seg_rank = np.arange(seg_poly.shape[0]) - np.repeat(seg_first, n_seg)
    seg_start = offs[:-1][seg_poly] + seg_rank * cfg.max_points
    seg_end = np.minimum(seg_start + cfg.max_points, offs[1:][seg_poly])
    seg_offsets = np.concatenate([[0], np.cumsum(seg_end - seg_start)]).astype(np.int64)
    # segments are contiguous slices in order, so the points array is unchanged
    center = pts[:, :2].astype(np.float64).mean(0) if pts.shape[0] else np.zeros(2)
    center = np.round(center, 0)  # whole metres: keeps the relative coordinates exact to represent
    rel = pts.astype(np.float64)
    rel[:, :2] -= center
    return MapSegments(points=rel.astype(np.float32), offsets=seg_offsets,
                       types=scene.map_types[seg_poly].astype(np.int8), center=center)


# --------------------------------------------------------------------------------------------------
# agents


def _window(arr: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """arr: [A, T, ...] -> [A, len(frames), ...], zero for frames outside [0, T)."""
    T = arr.shape[1]
    inside = (frames >= 0) & (frames < T)
    out = np.zeros((arr.shape[0], frames.shape[0]) + arr.shape[2:], arr.dtype)
    out[:, inside] = arr[:, frames[inside]]
    return out


def _rotate(xy: np.ndarray, c: float, s: float) -> np.ndarray:
    """Rotate [..., 2] by -heading given its cos/sin."""
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def select_agents_to_predict(scene: Scene, cfg: SampleConfig, cur: int, report: BuildReport) -> list[int]:
    """Indices of the tracks to forecast: the scene's own list if non-empty, else UniTraj's filter;
    then keep `cfg.object_types`. Agents invalid at the current frame are dropped and counted."""
    wanted = {int(ObjectType[name]) for name in cfg.object_types}
    T = scene.num_frames
    if scene.to_predict.any():
        candidates = np.flatnonzero(scene.to_predict)
    else:
        lo, hi = max(cur - cfg.past_len + 1, 0), min(cur + cfg.future_len + 1, T)
        window_valid = scene.valid[:, lo:hi]
        ratio = window_valid.sum(1) / float(cfg.past_len + cfg.future_len)
        types_ok = np.isin(scene.object_type, [ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST])
        cur_ok = scene.valid[:, cur] if cur < T else np.zeros(scene.num_tracks, bool)
        xy = scene.positions[:, lo:hi, :2]
        disp = np.where(window_valid, np.linalg.norm(xy - scene.positions[:, cur:cur + 1, :2], axis=-1), 0.0)
        moving = (scene.object_type != ObjectType.VEHICLE) | (disp.max(1, initial=0.0) >= cfg.min_vehicle_motion)
        candidates = np.flatnonzero(types_ok & cur_ok & (ratio >= cfg.min_valid_ratio) & moving)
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


def build_samples(scene: Scene, cfg: SampleConfig, segments: MapSegments | None = None
                  ) -> tuple[list[Sample], BuildReport]:
    """All samples of one scene. Samples whose future has no valid step are dropped and counted."""
    report = BuildReport()
    cur = scene.current_index if cfg.current_frame is None else int(cfg.current_frame)
    if not 0 <= cur < scene.num_frames:
        report.dropped["current_frame_outside_scene"] += 1
        return [], report
    targets = select_agents_to_predict(scene, cfg, cur, report)
    if not targets:
        return [], report
    if segments is None:
        segments = build_map_segments(scene, cfg)
    past_frames = np.arange(cur - cfg.past_len + 1, cur + 1)
    fut_frames = np.arange(cur + 1, cur + 1 + cfg.future_len)
    pos_p, pos_f = _window(scene.positions, past_frames), _window(scene.positions, fut_frames)
    head_p = _window(scene.headings, past_frames)
    vel_p, vel_f = _window(scene.velocities, past_frames), _window(scene.velocities, fut_frames)
    size_p = _window(scene.sizes, past_frames)
    valid_p, valid_f = _window(scene.valid, past_frames), _window(scene.valid, fut_frames)
    has_past = valid_p.any(1)
    cur_xy = scene.positions[:, cur, :2]

    samples = []
    for a in targets:
        if not valid_f[a].any():
            report.dropped["no_valid_future"] += 1
            continue
        ox, oy, oz = (float(v) for v in scene.positions[a, cur])
        heading = float(scene.headings[a, cur])
        c, s = np.cos(heading), np.sin(heading)
        # context agents: any valid past frame, nearest at the current frame, predicted agent first
        dist = np.linalg.norm(cur_xy - cur_xy[a], axis=-1)
        dist = np.where(scene.valid[:, cur], dist, 1e10)
        dist[a] = -1.0
        order = np.argsort(dist, kind="stable")
        order = order[has_past[order]][: cfg.max_agents]
        center = np.array([ox, oy, oz], np.float32)
        st = np.zeros((order.shape[0], cfg.past_len, 9), np.float32)
        st[..., 0:2] = _rotate(pos_p[order, :, :2] - center[:2], c, s)
        st[..., 2] = pos_p[order, :, 2] - oz
        st[..., 3:6] = size_p[order]
        st[..., 6] = _wrap(head_p[order] - heading)
        st[..., 7:9] = _rotate(vel_p[order], c, s)
        vp = valid_p[order]
        st[~vp] = 0.0
        fut = np.zeros((order.shape[0], cfg.future_len, 4), np.float32)
        fut[..., 0:2] = _rotate(pos_f[order, :, :2] - center[:2], c, s)
        fut[..., 2:4] = _rotate(vel_f[order], c, s)
        vf = valid_f[order]
        fut[~vf] = 0.0

        # map: nearest segments to a point `center_offset` ahead, within map_range of the agent
        origin = np.array([ox, oy, heading], np.float64)
        if segments.points.shape[0]:
            # candidates by bounding circle (cheap, per segment), exact distances on their points only
            rel_agent = np.array([ox, oy]) - segments.center
            near = np.linalg.norm(segments.seg_centers - rel_agent, axis=1) - segments.seg_radii
            cand = np.flatnonzero(near <= cfg.map_range + 1e-3)
            point_idx, cand_off = gather_segments(segments.offsets, cand)
            local = map_to_agent_frame(segments.points[point_idx], segments.center, origin, oz)
            ax, ay = cfg.center_offset
            lx, ly = local[:, 0].astype(np.float64), local[:, 1].astype(np.float64)
            starts = cand_off[:-1]
            if cand.size:
                seg_d = np.minimum.reduceat((lx - ax) ** 2 + (ly - ay) ** 2, starts)
                seg_near = np.minimum.reduceat(lx ** 2 + ly ** 2, starts)
            else:
                seg_d = seg_near = np.zeros(0)
            ok = np.flatnonzero(seg_near <= cfg.map_range ** 2)
            chosen = ok[np.argsort(seg_d[ok], kind="stable")][: cfg.max_polylines]
            chosen.sort()  # keep map order stable (input order) among the chosen
            keep = cand[chosen]
            sub_idx, moff = gather_segments(cand_off, chosen)
            mpts, mtypes = local[sub_idx], segments.types[keep]
        else:
            keep = np.zeros(0, np.int64)
            mpts, moff, mtypes = np.zeros((0, 3), np.float32), np.zeros(1, np.int64), np.zeros(0, np.int8)

        last = int(np.flatnonzero(vf[0])[-1])
        ttype = classify_trajectory(np.zeros(2), 0.0, st[0, -1, 7:9], fut[0, last, 0:2],
                                    float(_wrap(scene.headings[a, cur + 1 + last] - heading))
                                    if cur + 1 + last < scene.num_frames else 0.0, fut[0, last, 2:4])
        kd = kalman_difficulty(st[0, :, 0:2], vp[0], fut[0, :, 0:2], vf[0])
        samples.append(Sample(
            scenario_id=str(scene.scenario_id), track_id=str(scene.track_ids[a]),
            origin=origin,
            agent_states=st, agent_valid=vp, agent_type=scene.object_type[order].astype(np.int8),
            agent_is_sdc=scene.is_sdc[order].astype(bool), agent_future=fut, agent_future_valid=vf,
            map_points=mpts, map_offsets=moff, map_types=mtypes.astype(np.int8),
            object_type=int(scene.object_type[a]), trajectory_type=int(ttype), kalman_difficulty=kd,
            mode_label=int(scene.mode_label[a]) if scene.mode_label is not None else -1,
            origin_z=oz, map_source=segments, map_index=keep.astype(np.int32),
        ))
    report.samples = len(samples)
    return samples, report


def to_world(xy: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Map agent-frame points [..., 2] back to the world frame given origin (x, y, heading)."""
    c, s = np.cos(origin[2]), np.sin(origin[2])
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([c * x - s * y + origin[0], s * x + c * y + origin[1]], axis=-1)
