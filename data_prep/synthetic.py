"""Synthetic multimodal scenes: intersections where the same history leads to several futures.

Each scene is one junction (4-way crossing, T-junction, or a fork of curved roads) at a random
pose. Vehicles and cyclists drive along their incoming lane at a steady speed for the whole history,
then pick a branch ahead with unbalanced probabilities (straight 0.6 / right 0.25 / left 0.1 /
U-turn 0.05, renormalised over the branches the junction has) and a speed profile (constant /
accelerate / brake to a stop). Nothing in the history tells the branch or the profile apart, so the
future is genuinely multimodal given the past. `mode_label` records the branch rank (0 = likeliest).

Deterministic: scene `i` of seed `s` comes from `np.random.default_rng([s, i])` alone.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from data_prep.source import Failure, SceneSource
from unitraj_awta.geometry import wrap_angle
from unitraj_awta.scene import ObjectType, PolylineType, Scene, TrackRole, polylines_to_arrays

DT = 0.1
NUM_FRAMES = 81  # 21 past (incl. current) + 60 future
CURRENT = 20
LANE_WIDTH = 3.5
INNER_RADIUS = 12.0  # where arms meet the junction
ARM_LENGTH = 90.0
BRANCH_PROBS = (0.6, 0.25, 0.1, 0.05)  # by rank: straight, right, left, U-turn
SPEED_PROFILES = ("constant", "accelerate", "brake")
SPEED_PROFILE_PROBS = (0.6, 0.25, 0.15)
SIZES = {ObjectType.VEHICLE: (4.6, 1.9, 1.6), ObjectType.PEDESTRIAN: (0.6, 0.6, 1.7),
         ObjectType.CYCLIST: (1.8, 0.7, 1.7)}




def _left(d: np.ndarray) -> np.ndarray:
    return np.stack([-d[..., 1], d[..., 0]], axis=-1)


def _arc(start: np.ndarray, heading: float, curvature: float, length: float, step: float = 1.0) -> np.ndarray:
    """[n, 2] points of a constant-curvature curve."""
    s = np.arange(0.0, length + 1e-9, step)
    th = heading + curvature * s
    if abs(curvature) < 1e-9:
        xy = start + np.stack([np.cos(heading) * s, np.sin(heading) * s], -1)
    else:
        xy = start + np.stack([(np.sin(th) - np.sin(heading)) / curvature,
                               -(np.cos(th) - np.cos(heading)) / curvature], -1)
    return xy


def _tangents(xy: np.ndarray) -> np.ndarray:
    d = np.gradient(xy, axis=0)
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)


def _bezier(p0, d0, p3, d3, n: int = 40, h: float | None = None) -> np.ndarray:
    if h is None:
        h = 0.45 * float(np.linalg.norm(p3 - p0)) + 1.0
    p1, p2 = p0 + h * d0, p3 - h * d3
    t = np.linspace(0.0, 1.0, n)[:, None]
    return ((1 - t) ** 3) * p0 + 3 * ((1 - t) ** 2) * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3


class _Junction:
    """Lanes of one junction in its local frame: per arm an incoming and an outgoing lane."""

    def __init__(self, rng: np.random.Generator, kind: str):
        if kind == "cross":
            angles = np.array([0.0, 0.5, 1.0, 1.5]) * np.pi + rng.uniform(-0.15, 0.15, 4)
        elif kind == "tee":
            angles = np.array([0.0, 0.5, 1.0]) * np.pi + rng.uniform(-0.15, 0.15, 3)
        else:  # fork: one road splitting into two curved roads
            angles = np.array([np.pi, rng.uniform(0.25, 0.45), -rng.uniform(0.25, 0.45)])
        curv = rng.uniform(-1 / 120, 1 / 120, len(angles)) if kind != "cross" else np.zeros(len(angles))
        self.kind = kind
        self.angles = angles
        self.centerlines, self.incoming, self.outgoing = [], [], []
        for th, k in zip(angles, curv):
            u = np.array([np.cos(th), np.sin(th)])
            c = _arc(INNER_RADIUS * u, th, k, ARM_LENGTH)
            n = _left(_tangents(c))
            self.centerlines.append(c)
            self.incoming.append((c + n * LANE_WIDTH / 2)[::-1])  # drives towards the centre
            self.outgoing.append(c - n * LANE_WIDTH / 2)

    def branches(self, arm: int) -> list[tuple[int, np.ndarray]]:
        """(rank, connector polyline) of each branch from `arm`'s incoming lane, ranked
        straight, right, left, U-turn (only those the junction has)."""
        inc = self.incoming[arm]
        p0, d0 = inc[-1], _tangents(inc)[-1]
        heading_in = np.arctan2(d0[1], d0[0])
        options = []
        for j, out in enumerate(self.outgoing):
            d3 = _tangents(out)[0]
            turn = wrap_angle(np.arctan2(d3[1], d3[0]) - heading_in)
            if j == arm:
                kind = 3
            elif abs(turn) < np.pi / 4:
                kind = 0
            elif turn < 0:
                kind = 1
            else:
                kind = 2
            if kind == 3 and self.kind != "cross":
                continue
            h = 9.0 if kind == 3 else None
            options.append((kind, j, _bezier(p0, d0, out[0], d3, h=h)))
        options.sort(key=lambda o: o[0])
        return [(rank, np.concatenate([inc, conn[1:-1], self.outgoing[j]]))
                for rank, (_, j, conn) in enumerate(options)]


def _densify(path: np.ndarray, step: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-6])
    s, path = s[keep], path[keep]
    grid = np.arange(0.0, s[-1], step)
    return np.stack([np.interp(grid, s, path[:, 0]), np.interp(grid, s, path[:, 1])], -1), grid


NOMINAL_ACCEL = {"accelerate": 1.5, "brake": 2.5}  # centres of the drawn accelerations (m/s^2)


def _draw_accel(rng: np.random.Generator, profile: str) -> float:
    """The profile's acceleration magnitude (0 for constant speed): one draw around `NOMINAL_ACCEL`."""
    if profile == "accelerate":
        return float(np.clip(rng.normal(NOMINAL_ACCEL[profile], 0.1), 1.2, 1.8))
    if profile == "brake":
        return float(np.clip(rng.normal(NOMINAL_ACCEL[profile], 0.15), 2.0, 3.0))
    return 0.0


def _speed_profile(profile: str, v0: float, a: float) -> np.ndarray:
    """[NUM_FRAMES] speed; constant over the history for every profile."""
    t = (np.arange(NUM_FRAMES) - CURRENT) * DT
    v = np.full(NUM_FRAMES, v0)
    fut = t > 0
    # near-discrete profiles: the modes of the future are distinct, so MissRate@2m can be earned
    if profile == "accelerate":
        v[fut] = np.minimum(v0 + a * t[fut], v0 + 7.0)
    elif profile == "brake":
        v[fut] = np.maximum(v0 - a * t[fut], 0.0)
    return v


def _follow(path: np.ndarray, s_cur: float, v: np.ndarray, lateral: float):
    """Noise-free positions [F, 2] and headings [F] of an agent at speeds `v` [F] along `path`."""
    dense, grid = _densify(path)
    s = s_cur + np.concatenate([[0.0], np.cumsum(v[1:] * DT)]) - np.sum(v[1:CURRENT + 1] * DT)
    s = np.clip(s, 0.0, grid[-1])
    xy = np.stack([np.interp(s, grid, dense[:, 0]), np.interp(s, grid, dense[:, 1])], -1)
    tang = _tangents(dense)
    tx, ty = np.interp(s, grid, tang[:, 0]), np.interp(s, grid, tang[:, 1])
    heading = np.arctan2(ty, tx)
    d = np.stack([np.cos(heading), np.sin(heading)], -1)
    return xy + _left(d) * lateral, heading, d


def _drive(rng, path: np.ndarray, s_cur: float, profile: str, v0: float, lateral: float):
    """Positions [F, 2], headings [F], velocities [F, 2] of an agent following `path`."""
    v = _speed_profile(profile, v0, _draw_accel(rng, profile))
    xy, heading, d = _follow(path, s_cur, v, lateral)
    xy = xy + rng.normal(0.0, 0.03, xy.shape)
    vel = d * v[:, None] + rng.normal(0.0, 0.05, xy.shape)
    return xy, heading, vel


@dataclass
class Futures:
    """The possible futures of one generated agent: every branch x speed profile at the nominal
    acceleration, without noise, from the agent's own history (same speed, lane offset, position).

    Attributes:
        xy: [J, NUM_FRAMES - CURRENT - 1, 2] world positions of the future frames.
        prob: [J] the generator's probability of each (branch, profile); sums to 1.
        branch: [J] branch rank (0 = straight, the likeliest); profile: [J] index into `SPEED_PROFILES`.
    """

    xy: np.ndarray
    prob: np.ndarray
    branch: np.ndarray
    profile: np.ndarray


def _alternatives(branches: list, s_cur: float, v0: float, lateral: float) -> tuple[list, list, list, list]:
    """Local-frame future positions, probabilities, branch ranks and profiles of every alternative.
    Draws nothing: the scene's random stream is the same whether the alternatives are made or not."""
    probs = np.array(BRANCH_PROBS[:len(branches)])
    probs = probs / probs.sum()
    xy, prob, branch, profile = [], [], [], []
    for rank, path in branches:
        for j, name in enumerate(SPEED_PROFILES):
            v = _speed_profile(name, v0, NOMINAL_ACCEL.get(name, 0.0))
            xy.append(_follow(path, s_cur, v, lateral)[0][CURRENT + 1:])
            prob.append(probs[rank] * SPEED_PROFILE_PROBS[j])
            branch.append(rank)
            profile.append(j)
    return xy, prob, branch, profile


def generate_scene(rng: np.random.Generator, index: int, dense: bool = False, seed: int = 0) -> Scene:
    """One synthetic scene. `dense=True` adds parked cars, pedestrians and extra map features up to a
    realistic size (~80 tracks, ~300 polylines), for benchmarks of the readers and the pipeline."""
    return _generate(rng, index, dense, seed)[0]


def scene_futures(seed: int, index: int, dense: bool = False) -> dict[str, Futures]:
    """Track id -> `Futures` of every moving agent of scene `index` of `seed` (as `SyntheticSource` makes
    it), regenerated from the seed: the reference forecasts (oracle, best single trajectory) of a cache."""
    return _generate(np.random.default_rng([seed, index]), index, dense, seed)[1]


def _generate(rng: np.random.Generator, index: int, dense: bool, seed: int) -> tuple[Scene, dict[str, Futures]]:
    kind = ("cross", "tee", "fork")[int(rng.choice(3, p=[0.5, 0.3, 0.2]))]
    junction = _Junction(rng, kind)
    F = NUM_FRAMES
    tracks = []  # (type, xy[F,2], heading[F], vel[F,2], valid[F], to_predict, mode_label)
    alternatives = []  # (track index, _alternatives(...)) of the movers

    n_movers = int(rng.integers(2, 7))
    for m in range(n_movers):
        arm = int(rng.integers(len(junction.angles)))
        if kind == "fork" and rng.random() < 0.7:
            arm = 0  # most traffic comes up the stem of the fork
        branches = junction.branches(arm)
        probs = np.array(BRANCH_PROBS[:len(branches)])
        rank = int(rng.choice(len(branches), p=probs / probs.sum()))
        path = branches[rank][1]
        otype = ObjectType.CYCLIST if rng.random() < 0.15 else ObjectType.VEHICLE
        v0 = rng.uniform(4.0, 6.0) if otype == ObjectType.CYCLIST else rng.uniform(7.0, 13.0)
        profile = SPEED_PROFILES[int(rng.choice(3, p=SPEED_PROFILE_PROBS))]
        dist_to_junction = rng.uniform(4.0, 30.0) + 18.0 * (m % 2)
        s_cur = ARM_LENGTH - dist_to_junction
        lateral = rng.normal(0.0, 0.15)
        alternatives.append((len(tracks), _alternatives(branches, s_cur, v0, lateral)))
        xy, hd, vel = _drive(rng, path, s_cur, profile, v0, lateral)
        valid = np.ones(F, bool)
        if m > 0 and rng.random() < 0.3:  # some context tracks start late or end early
            if rng.random() < 0.5:
                valid[: int(rng.integers(1, CURRENT))] = False
            else:
                valid[int(rng.integers(CURRENT + 20, F)):] = False
        tracks.append((otype, xy, hd, vel, valid, True, rank))

    for _ in range(int(rng.integers(0, 3))):  # pedestrians crossing an arm
        arm = int(rng.integers(len(junction.angles)))
        c = junction.centerlines[arm][3]
        n = _left(_tangents(junction.centerlines[arm])[3])
        side = 1.0 if rng.random() < 0.5 else -1.0
        start = c + side * n * (LANE_WIDTH + 1.5)
        speed = rng.uniform(1.0, 1.6)
        t = (np.arange(F) - rng.integers(0, CURRENT)) * DT
        xy = start - side * n * speed * np.clip(t, 0, None)[:, None] + rng.normal(0, 0.02, (F, 2))
        hd = np.full(F, np.arctan2(-side * n[1], -side * n[0]))
        vel = np.where((t > 0)[:, None], -side * n * speed, 0.0)
        tracks.append((ObjectType.PEDESTRIAN, xy, hd, vel, np.ones(F, bool), False, -1))

    polylines, types = [], []
    for arm, c in enumerate(junction.centerlines):
        n = _left(_tangents(c))
        polylines += [junction.incoming[arm], junction.outgoing[arm], c,
                      c + n * LANE_WIDTH, c - n * LANE_WIDTH]
        types += [PolylineType.LANE_SURFACE_STREET, PolylineType.LANE_SURFACE_STREET,
                  PolylineType.ROAD_LINE_SOLID_DOUBLE_YELLOW, PolylineType.ROAD_EDGE_BOUNDARY,
                  PolylineType.ROAD_EDGE_BOUNDARY]
        for _, path in junction.branches(arm):  # connectors only (the arms are already there)
            k0, k1 = len(junction.incoming[arm]) - 1, len(path) - len(junction.outgoing[0]) + 1
            polylines.append(path[k0:k1])
            types.append(PolylineType.LANE_SURFACE_STREET)
        # crosswalk across the arm just outside the junction
        p, q = c[1], c[4]
        nn = n[1] * (LANE_WIDTH + 0.5)
        polylines.append(np.stack([p + nn, q + nn, q - nn, p - nn, p + nn]))
        types.append(PolylineType.CROSSWALK)
        if kind == "tee" and arm == 1:
            polylines.append(junction.incoming[arm][-1:] + n[0] * LANE_WIDTH)
            types.append(PolylineType.STOP_SIGN)

    if dense:
        for _ in range(70):  # parked cars along the road edges and pedestrians on the sidewalks
            arm = int(rng.integers(len(junction.angles)))
            c = junction.centerlines[arm]
            i = int(rng.integers(10, len(c) - 1))
            n = _left(_tangents(c))[i]
            ped = rng.random() < 0.4
            pos = c[i] + n * (LANE_WIDTH + (2.5 if ped else 1.2)) * (1 if rng.random() < 0.5 else -1)
            xy = np.repeat(pos[None], F, 0) + rng.normal(0, 0.02, (F, 2))
            hd = np.full(F, np.arctan2(*_tangents(c)[i][::-1]))
            valid = np.ones(F, bool)
            valid[: int(rng.integers(0, 40))] = False
            tracks.append((ObjectType.PEDESTRIAN if ped else ObjectType.VEHICLE, xy, hd,
                           np.zeros((F, 2)), valid, False, -1))
        for _ in range(250):  # driveways, short road lines, speed bumps
            arm = int(rng.integers(len(junction.angles)))
            c = junction.centerlines[arm]
            i = int(rng.integers(5, len(c) - 6))
            n = _left(_tangents(c))[i]
            side = 1 if rng.random() < 0.5 else -1
            a = c[i] + side * n * LANE_WIDTH
            polylines.append(np.stack([a, a + side * n * 6.0, c[i + 4] + side * n * (LANE_WIDTH + 6.0)]))
            types.append([PolylineType.DRIVEWAY, PolylineType.ROAD_LINE_BROKEN_SINGLE_WHITE,
                          PolylineType.SPEED_BUMP][int(rng.integers(3))])

    # random world pose, so nothing is aligned with the axes
    yaw = rng.uniform(-np.pi, np.pi)
    shift = rng.uniform(-2000, 2000, 2)
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    A = len(tracks)
    positions = np.zeros((A, F, 3), np.float32)
    headings = np.zeros((A, F), np.float32)
    velocities = np.zeros((A, F, 2), np.float32)
    valid = np.zeros((A, F), bool)
    for a, (_, xy, hd, vel, v, _, _) in enumerate(tracks):
        positions[a, :, :2] = xy @ R.T + shift
        positions[a, :, 2] = 0.2
        headings[a] = wrap_angle(hd + yaw)
        velocities[a] = vel @ R.T
        valid[a] = v
    positions[~valid] = 0.0
    headings[~valid] = 0.0
    velocities[~valid] = 0.0
    otypes = np.array([int(t[0]) for t in tracks], np.int8)
    sizes = np.zeros((A, F, 3), np.float32)
    for a, t in enumerate(otypes):
        sizes[a] = SIZES[ObjectType(int(t))]
    sizes[~valid] = 0.0
    to_predict = np.array([t[5] for t in tracks], bool)
    map_points, map_offsets = polylines_to_arrays([p @ R.T + shift for p in polylines])
    is_sdc = np.zeros(A, bool)
    is_sdc[0] = True
    role = np.where(to_predict, TrackRole.SCORED, TrackRole.UNSCORED).astype(np.int8)
    role[0] = TrackRole.FOCAL
    futures = {str(a): Futures(xy=np.stack(xy) @ R.T + shift, prob=np.array(prob), branch=np.array(branch),
                               profile=np.array(profile)) for a, (xy, prob, branch, profile) in alternatives}
    scene = Scene(
        scenario_id=f"synthetic-{seed}-{index:07d}", source="synthetic",
        timestamps=np.arange(F, dtype=np.float64) * DT, current_index=CURRENT,
        track_ids=np.array([str(a) for a in range(A)]), object_type=otypes, role=role, is_sdc=is_sdc,
        to_predict=to_predict, positions=positions, headings=headings, velocities=velocities,
        sizes=sizes, valid=valid, map_points=map_points, map_offsets=map_offsets,
        map_types=np.array(types, np.int8), map_ids=np.arange(len(types), dtype=np.int64),
        mode_label=np.array([t[6] for t in tracks], np.int64), meta={"junction": kind},
    ).validate()
    return scene, futures


class SyntheticSource(SceneSource):
    """`num_scenes` synthetic scenes of one seed; a work item is a scene index."""

    name = "synthetic"
    items_per_shard = 64

    def __init__(self, num_scenes: int, seed: int = 0, dense: bool = False):
        if num_scenes <= 0:
            raise ValueError(f"--num-scenes must be positive, got {num_scenes}")
        self.num_scenes, self.seed, self.dense = num_scenes, seed, dense

    def settings(self) -> dict:
        return {"num_scenes": int(self.num_scenes), "seed": int(self.seed), "dense": bool(self.dense)}

    def work_items(self) -> list[str]:
        return [str(i) for i in range(self.num_scenes)]

    def read(self, item: str) -> Iterator[Scene | Failure]:
        i = int(item)
        try:
            yield generate_scene(np.random.default_rng([self.seed, i]), i, dense=self.dense, seed=self.seed)
        except Exception as exc:  # never raise out of read
            yield Failure(f"synthetic:seed={self.seed}", item, f"generation failed: {exc!r}")
