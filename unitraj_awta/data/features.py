"""Model features from a sample's base quantities (docs/method.md §8 layout), computed at load time.

Agent features, per frame (Fa = 18 + Tp, 39 at Tp = 21):
    0:3 x, y, z · 3:6 length, width, height · 6:11 one-hot vehicle / pedestrian / cyclist / is-target /
    is-SDC · 11:11+Tp one-hot frame index · 11+Tp time (s) · sin ψ, cos ψ · vx, vy · ax, ay.
Map features, per point (29): 0:3 x, y, z · 3:6 unit direction from the previous point ·
    6:9 previous point · 9:29 one-hot of the 20 polyline types.
Everything is zero where the frame / point is invalid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unitraj_awta.scene import NUM_POLYLINE_TYPES, ObjectType

MAP_FEAT_DIM = 9 + NUM_POLYLINE_TYPES


def agent_feat_dim(past_len: int) -> int:
    return 18 + past_len


@dataclass(frozen=True)
class FeatureConfig:
    """Load-time feature options (not part of the cache key)."""

    dt: float = 0.1
    mask_z: bool = True
    mask_size: bool = True


def agent_features(states: np.ndarray, valid: np.ndarray, types: np.ndarray, is_sdc: np.ndarray,
                   cfg: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """states: [N, Tp, 9], valid: [N, Tp], types: [N], is_sdc: [N] -> [N, Tp, 18 + Tp] float32."""
    N, Tp, _ = states.shape
    f = np.zeros((N, Tp, 18 + Tp), np.float32)
    f[..., 0:3] = states[..., 0:3]
    if cfg.mask_z:
        f[..., 2] = 0.0
    if not cfg.mask_size:
        f[..., 3:6] = states[..., 3:6]
    f[..., 6] = (types == ObjectType.VEHICLE)[:, None]
    f[..., 7] = (types == ObjectType.PEDESTRIAN)[:, None]
    f[..., 8] = (types == ObjectType.CYCLIST)[:, None]
    f[0, :, 9] = 1.0  # agent 0 is the one to predict
    f[..., 10] = is_sdc[:, None]
    f[:, np.arange(Tp), 11 + np.arange(Tp)] = 1.0
    f[..., 11 + Tp] = np.arange(Tp, dtype=np.float32) * cfg.dt
    f[..., 12 + Tp] = np.sin(states[..., 6])
    f[..., 13 + Tp] = np.cos(states[..., 6])
    vel = states[..., 7:9]
    f[..., 14 + Tp:16 + Tp] = vel
    acc = np.zeros_like(vel)
    if Tp > 1:
        # a difference is only meaningful between two valid frames
        both = valid[:, 1:] & valid[:, :-1]
        acc[:, 1:] = np.where(both[..., None], (vel[:, 1:] - vel[:, :-1]) / cfg.dt, 0.0)
        acc[:, 0] = acc[:, 1]
    f[..., 16 + Tp:18 + Tp] = acc
    f[~valid] = 0.0
    return f


def map_features(points: np.ndarray, offsets: np.ndarray, types: np.ndarray,
                 cfg: FeatureConfig = FeatureConfig()) -> tuple[np.ndarray, np.ndarray]:
    """points: [Q, 3], offsets: [M + 1], types: [M] -> (feats [M, P, 29], mask [M, P]) with P the
    longest segment. The first point of a segment has itself as previous point and the direction of
    the following step (so no valid point has a zero direction unless the segment is one point)."""
    M = types.shape[0]
    counts = np.diff(offsets)
    P = int(counts.max()) if M else 0
    feats = np.zeros((M, P, MAP_FEAT_DIM), np.float32)
    mask = np.zeros((M, P), bool)
    if M == 0:
        return feats, mask
    Q = points.shape[0]
    seg = np.repeat(np.arange(M), counts)
    k = np.arange(Q) - offsets[:-1][seg]
    first = k == 0
    prev = np.empty_like(points)
    prev[1:] = points[:-1]
    prev[first] = points[first]
    step = points - prev
    # the first point takes the direction of the step after it (when its segment has one)
    nxt = np.flatnonzero(first & (counts[seg] > 1))
    step[nxt] = points[nxt + 1] - points[nxt]
    norm = np.linalg.norm(step, axis=-1, keepdims=True)
    direction = np.divide(step, norm, out=np.zeros_like(step), where=norm > 1e-6)
    per_point = np.zeros((Q, MAP_FEAT_DIM), np.float32)
    per_point[:, 0:3] = points
    per_point[:, 3:6] = direction
    per_point[:, 6:9] = prev
    if cfg.mask_z:
        per_point[:, 2] = 0.0
        per_point[:, 8] = 0.0
    per_point[np.arange(Q), 9 + types[seg].astype(np.int64)] = 1.0
    feats[seg, k] = per_point
    mask[seg, k] = True
    return feats, mask


def agent_length_columns(past_len: int) -> list[int]:
    """Agent feature columns measured in metres (or m/s, m/s^2): x, y, z, sizes, velocity, acceleration."""
    return [*range(0, 6), *range(14 + past_len, 18 + past_len)]


#: map feature columns measured in metres: the point and the previous point (directions are unit vectors)
MAP_LENGTH_COLUMNS = [0, 1, 2, 6, 7, 8]
