"""Small geometry and time-axis helpers shared by the data, metrics and plotting code.

Frames: an agent frame is given by its origin (world x, y, heading); its x axis points along the
heading. `to_agent_frame` and `to_world` are inverse of each other; `rotate_into_frame` /
`rotate_out_of_frame` are their rotations alone, for vectors (velocities) and for callers that
subtract the origin in their own precision.
"""

from __future__ import annotations

from typing import overload

import numpy as np
import torch


def wrap_angle(a):
    """Angle(s) in radians wrapped to [-pi, pi); numpy arrays or floats (same type back)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def rotate_into_frame(xy: np.ndarray, c, s) -> np.ndarray:
    """[..., 2] world-aligned vectors -> [..., 2] in a frame of heading h, given c = cos h, s = sin h
    (a rotation by -h)."""
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1)


def rotate_out_of_frame(xy: np.ndarray, c, s) -> np.ndarray:
    """Inverse of `rotate_into_frame`: [..., 2] in the frame of heading h -> world-aligned (a rotation by h)."""
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def to_agent_frame(xy: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """World points [..., 2] into the agent frame of `origin` (x, y, heading): the inverse of `to_world`."""
    c, s = np.cos(origin[2]), np.sin(origin[2])
    return rotate_into_frame(np.stack([xy[..., 0] - origin[0], xy[..., 1] - origin[1]], axis=-1), c, s)


def to_world(xy: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Agent-frame points [..., 2] back to the world frame given origin (x, y, heading); `origin`'s
    three entries may be arrays broadcasting against xy[..., 0]."""
    world = rotate_out_of_frame(xy, np.cos(origin[2]), np.sin(origin[2]))
    return np.stack([world[..., 0] + origin[0], world[..., 1] + origin[1]], axis=-1)


@overload
def last_valid_index(valid: torch.Tensor) -> torch.Tensor: ...
@overload
def last_valid_index(valid: np.ndarray) -> np.ndarray: ...
def last_valid_index(valid):
    """valid: [..., T] bool (tensor or numpy array) -> [...] int64 of the same kind, the index of the
    last True step (T - 1 when none is)."""
    T = valid.shape[-1]
    if isinstance(valid, torch.Tensor):
        return T - 1 - torch.argmax(valid.flip(-1).to(torch.int8), dim=-1)
    return (T - 1 - np.argmax(np.asarray(valid)[..., ::-1], axis=-1)).astype(np.int64)
