"""Model features from a sample's base quantities (SPEC §8 layout), computed at load time.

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
    seg = np.repeat(np.arange(M), counts)
    k = np.arange(points.shape[0]) - offsets[:-1][seg]
    first = k == 0
    prev = np.where(first[:, None], points, np.roll(points, 1, axis=0))
    nxt_idx = np.minimum(np.arange(points.shape[0]) + 1, points.shape[0] - 1)
    has_next = ~first | (counts[seg] > 1)
    step = points - prev
    step[first] = np.where(has_next[first, None], points[nxt_idx[first]] - points[first], 0.0)
    norm = np.linalg.norm(step, axis=-1, keepdims=True)
    direction = np.where(norm > 1e-6, step / np.maximum(norm, 1e-6), 0.0)
    xyz = points.copy()
    if cfg.mask_z:
        xyz[:, 2] = 0.0
        prev = prev.copy()
        prev[:, 2] = 0.0
    feats[seg, k, 0:3] = xyz
    feats[seg, k, 3:6] = direction
    feats[seg, k, 6:9] = prev
    feats[seg, k, 9 + types[seg].astype(np.int64)] = 1.0
    mask[seg, k] = True
    return feats, mask
