"""Small geometry and time-axis helpers shared by the data, metrics and plotting code."""

from __future__ import annotations

import numpy as np
import torch


def wrap_angle(a):
    """Angle(s) in radians wrapped to [-pi, pi); numpy arrays or floats (same type back)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def last_valid_index(valid: torch.Tensor) -> torch.Tensor:
    """valid: [..., T] bool -> [...] long, the index of the last True step (T - 1 when none is)."""
    T = valid.shape[-1]
    return T - 1 - torch.argmax(valid.flip(-1).to(torch.int8), dim=-1)
