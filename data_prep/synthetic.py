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

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from data_prep.source import Failure, SceneSource
from data_prep.synthetic_roads import (
    ARM_LENGTH,
    LANE_WIDTH,
    Junction,
    clutter_feature,
    densify,
    junction_map,
    left_normal,
    tangents,
)
from unitraj_awta.geometry import wrap_angle
from unitraj_awta.scene import ObjectType, Scene, TrackRole, map_fields

DT = 0.1
NUM_FRAMES = 81  # 21 past (incl. current) + 60 future
CURRENT = 20
BRANCH_PROBS = (0.6, 0.25, 0.1, 0.05)  # by rank: straight, right, left, U-turn
SPEED_PROFILES = ("constant", "accelerate", "brake")
SPEED_PROFILE_PROBS = (0.6, 0.25, 0.15)
SIZES = {ObjectType.VEHICLE: (4.6, 1.9, 1.6), ObjectType.PEDESTRIAN: (0.6, 0.6, 1.7),
         ObjectType.CYCLIST: (1.8, 0.7, 1.7)}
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
    dense, grid = densify(path)
    s = s_cur + np.concatenate([[0.0], np.cumsum(v[1:] * DT)]) - np.sum(v[1:CURRENT + 1] * DT)
    s = np.clip(s, 0.0, grid[-1])
    xy = np.stack([np.interp(s, grid, dense[:, 0]), np.interp(s, grid, dense[:, 1])], -1)
    tang = tangents(dense)
    tx, ty = np.interp(s, grid, tang[:, 0]), np.interp(s, grid, tang[:, 1])
    heading = np.arctan2(ty, tx)
    d = np.stack([np.cos(heading), np.sin(heading)], -1)
    return xy + left_normal(d) * lateral, heading, d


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


def _alternatives(branches: list, s_cur: float, v0: float, lateral: float) -> Futures:
    """`Futures` (in the junction's frame) of every branch x profile of an agent at `s_cur` on its lane.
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
    return Futures(xy=np.stack(xy), prob=np.array(prob), branch=np.array(branch), profile=np.array(profile))


@dataclass
class _Track:
    """One generated track in the junction's frame, over the scene's F = NUM_FRAMES frames.

    xy: [F, 2]; heading: [F]; velocity: [F, 2]; valid: [F] bool; mode_label: the branch rank of a
    mover, -1 otherwise.
    """

    object_type: ObjectType
    xy: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray
    valid: np.ndarray
    to_predict: bool = False
    mode_label: int = -1


def generate_scene(rng: np.random.Generator, index: int, dense: bool = False, seed: int = 0) -> Scene:
    """One synthetic scene. `dense=True` adds parked cars, pedestrians and extra map features up to a
    realistic size (~80 tracks, ~300 polylines), for benchmarks of the readers and the pipeline."""
    return _generate(rng, index, dense, seed)[0]


def scene_futures(seed: int, index: int, dense: bool = False) -> dict[str, Futures]:
    """Track id -> `Futures` of every moving agent of scene `index` of `seed` (as `SyntheticSource` makes
    it), regenerated from the seed: the reference forecasts (oracle, best single trajectory) of a cache."""
    return _generate(np.random.default_rng([seed, index]), index, dense, seed)[1]


def _generate(rng: np.random.Generator, index: int, dense: bool, seed: int) -> tuple[Scene, dict[str, Futures]]:
    """The scene and its movers' futures, drawn in this order: junction, movers, crossing pedestrians,
    (dense: parked agents, then extra map features), world pose."""
    kind = ("cross", "tee", "fork")[int(rng.choice(3, p=[0.5, 0.3, 0.2]))]
    junction = Junction(rng, kind)
    tracks: list[_Track] = []
    futures: dict[int, Futures] = {}  # track index -> futures, in the junction's frame
    for m in range(int(rng.integers(2, 7))):
        track, futures[len(tracks)] = _mover(rng, junction, first=m == 0, far=m % 2 == 1)
        tracks.append(track)
    tracks += [_crossing_pedestrian(rng, junction) for _ in range(int(rng.integers(0, 3)))]
    polylines, types = junction_map(junction)
    if dense:
        tracks += [_parked_agent(rng, junction) for _ in range(70)]
        for _ in range(250):
            polyline, ptype = clutter_feature(rng, junction)
            polylines.append(polyline)
            types.append(ptype)
    # random world pose, so nothing is aligned with the axes
    yaw = rng.uniform(-np.pi, np.pi)
    shift = rng.uniform(-2000, 2000, 2)
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    scene = _scene(f"synthetic-{seed}-{index:07d}", kind, tracks, polylines, types, yaw, R, shift)
    return scene, {str(a): dataclasses.replace(f, xy=f.xy @ R.T + shift) for a, f in futures.items()}


def _mover(rng: np.random.Generator, junction: Junction, first: bool, far: bool) -> tuple[_Track, Futures]:
    """A vehicle or cyclist coming up an arm to the junction, with a drawn branch and speed profile, and
    the futures it could have had. `far`: starts 18 m farther back; the `first` one is always valid."""
    arm = int(rng.integers(len(junction.angles)))
    if junction.kind == "fork" and rng.random() < 0.7:
        arm = 0  # most traffic comes up the stem of the fork
    branches = junction.branches(arm)
    probs = np.array(BRANCH_PROBS[:len(branches)])
    rank = int(rng.choice(len(branches), p=probs / probs.sum()))
    path = branches[rank][1]
    otype = ObjectType.CYCLIST if rng.random() < 0.15 else ObjectType.VEHICLE
    v0 = rng.uniform(4.0, 6.0) if otype == ObjectType.CYCLIST else rng.uniform(7.0, 13.0)
    profile = SPEED_PROFILES[int(rng.choice(3, p=SPEED_PROFILE_PROBS))]
    dist_to_junction = rng.uniform(4.0, 30.0) + 18.0 * far
    s_cur = ARM_LENGTH - dist_to_junction
    lateral = rng.normal(0.0, 0.15)
    futures = _alternatives(branches, s_cur, v0, lateral)
    xy, heading, velocity = _drive(rng, path, s_cur, profile, v0, lateral)
    valid = np.ones(NUM_FRAMES, bool)
    if not first and rng.random() < 0.3:  # some context tracks start late or end early
        if rng.random() < 0.5:
            valid[: int(rng.integers(1, CURRENT))] = False
        else:
            valid[int(rng.integers(CURRENT + 20, NUM_FRAMES)):] = False
    return _Track(otype, xy, heading, velocity, valid, to_predict=True, mode_label=rank), futures


def _crossing_pedestrian(rng: np.random.Generator, junction: Junction) -> _Track:
    """A pedestrian walking across an arm near the junction, starting at a drawn frame of the history."""
    F = NUM_FRAMES
    arm = int(rng.integers(len(junction.angles)))
    c = junction.centerlines[arm][3]
    n = left_normal(tangents(junction.centerlines[arm])[3])
    side = 1.0 if rng.random() < 0.5 else -1.0
    start = c + side * n * (LANE_WIDTH + 1.5)
    speed = rng.uniform(1.0, 1.6)
    t = (np.arange(F) - rng.integers(0, CURRENT)) * DT
    xy = start - side * n * speed * np.clip(t, 0, None)[:, None] + rng.normal(0, 0.02, (F, 2))
    heading = np.full(F, np.arctan2(-side * n[1], -side * n[0]))
    velocity = np.where((t > 0)[:, None], -side * n * speed, 0.0)
    return _Track(ObjectType.PEDESTRIAN, xy, heading, velocity, np.ones(F, bool))


def _parked_agent(rng: np.random.Generator, junction: Junction) -> _Track:
    """A parked car along a road edge or a pedestrian standing on a sidewalk (dense scenes)."""
    F = NUM_FRAMES
    arm = int(rng.integers(len(junction.angles)))
    c = junction.centerlines[arm]
    i = int(rng.integers(10, len(c) - 1))
    n = left_normal(tangents(c))[i]
    ped = rng.random() < 0.4
    pos = c[i] + n * (LANE_WIDTH + (2.5 if ped else 1.2)) * (1 if rng.random() < 0.5 else -1)
    xy = np.repeat(pos[None], F, 0) + rng.normal(0, 0.02, (F, 2))
    heading = np.full(F, np.arctan2(*tangents(c)[i][::-1]))
    valid = np.ones(F, bool)
    valid[: int(rng.integers(0, 40))] = False
    return _Track(ObjectType.PEDESTRIAN if ped else ObjectType.VEHICLE, xy, heading, np.zeros((F, 2)), valid)


def _scene(scenario_id: str, kind: str, tracks: list[_Track], polylines: list[np.ndarray], types: list,
           yaw: float, R: np.ndarray, shift: np.ndarray) -> Scene:
    """The validated `Scene` of tracks and map in the junction's frame, placed in the world by the
    rotation `R` (of angle `yaw`) and `shift`. Track 0 is the SDC and the focal track."""
    A, F = len(tracks), NUM_FRAMES
    positions = np.zeros((A, F, 3), np.float32)
    headings = np.zeros((A, F), np.float32)
    velocities = np.zeros((A, F, 2), np.float32)
    valid = np.zeros((A, F), bool)
    for a, track in enumerate(tracks):
        positions[a, :, :2] = track.xy @ R.T + shift
        positions[a, :, 2] = 0.2
        headings[a] = wrap_angle(track.heading + yaw)
        velocities[a] = track.velocity @ R.T
        valid[a] = track.valid
    positions[~valid] = 0.0
    headings[~valid] = 0.0
    velocities[~valid] = 0.0
    object_type = np.array([int(t.object_type) for t in tracks], np.int8)
    sizes = np.zeros((A, F, 3), np.float32)
    for a, t in enumerate(object_type):
        sizes[a] = SIZES[ObjectType(int(t))]
    sizes[~valid] = 0.0
    to_predict = np.array([t.to_predict for t in tracks], bool)
    is_sdc = np.zeros(A, bool)
    is_sdc[0] = True
    role = np.where(to_predict, TrackRole.SCORED, TrackRole.UNSCORED).astype(np.int8)
    role[0] = TrackRole.FOCAL
    return Scene(
        scenario_id=scenario_id, source="synthetic",
        timestamps=np.arange(F, dtype=np.float64) * DT, current_index=CURRENT,
        track_ids=np.array([str(a) for a in range(A)]), object_type=object_type, role=role, is_sdc=is_sdc,
        to_predict=to_predict, positions=positions, headings=headings, velocities=velocities,
        sizes=sizes, valid=valid, **map_fields([p @ R.T + shift for p in polylines], types, np.arange(len(types))),
        mode_label=np.array([t.mode_label for t in tracks], np.int64), meta={"junction": kind},
    ).validate()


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
