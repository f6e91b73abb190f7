"""Per-hypothesis regression losses, summed over the valid steps (SPEC §2).

Every function works on any leading dimensions that broadcast: for K hypotheses pass
``pred: [B, K, T, C]`` with ``target: [B, 1, T, 2]`` and ``mask: [B, 1, T]`` and get ``[B, K]`` in one
batched computation (no loop over modes); for MTR's dense future pass ``[B, N, T, C]`` with
``[B, N, T, 2]`` and get ``[B, N]``. Invalid steps contribute exactly 0 (value and gradient).
"""

from __future__ import annotations

import torch

Tensor = torch.Tensor

LOG_STD_MIN, LOG_STD_MAX = -1.609, 5.0  # sigma in [0.2, 148] m
RHO_LIMIT = 0.5


def _masked_sum(x: Tensor, mask: Tensor) -> Tensor:
    """Sum of `x` [..., T] over the valid steps of `mask` [..., T] (bool, broadcastable)."""
    # where, not a product: a value at an invalid step can never leak in (not even 0 * inf = nan).
    return torch.where(mask, x, x.new_zeros(())).sum(dim=-1)


def gaussian_nll(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Bivariate Gaussian NLL of the official code, summed over valid steps.

    ``log sx + log sy + 0.5 log(1 - r^2) + (dx^2/sx^2 + dy^2/sy^2 - 2 r dx dy/(sx sy)) / (2 (1 - r^2))``
    with ``d = target - mu``, log sigma clipped to [-1.609, 5.0], rho to [-0.5, 0.5], no log(2 pi).

    Args:
        pred: [..., T, >=5] (mu_x, mu_y, log_sigma_x, log_sigma_y, rho, ...).
        target: [..., T, >=2] (x, y, ...), broadcastable to `pred`.
        mask: [..., T] bool valid steps, broadcastable.

    Returns:
        [...] NLL summed over the valid steps.
    """
    log_sx = pred[..., 2].clamp(LOG_STD_MIN, LOG_STD_MAX)
    log_sy = pred[..., 3].clamp(LOG_STD_MIN, LOG_STD_MAX)
    rho = pred[..., 4].clamp(-RHO_LIMIT, RHO_LIMIT)
    zx = (target[..., 0] - pred[..., 0]) * torch.exp(-log_sx)  # dx / sigma_x
    zy = (target[..., 1] - pred[..., 1]) * torch.exp(-log_sy)
    one_m_r2 = 1.0 - rho * rho
    nll = (log_sx + log_sy + 0.5 * torch.log(one_m_r2)
           + (zx * zx + zy * zy - 2.0 * rho * zx * zy) / (2.0 * one_m_r2))
    return _masked_sum(nll, mask)


def l2(pred_pos: Tensor, target: Tensor, mask: Tensor, squared: bool = False) -> Tensor:
    """Euclidean error ``||mu - y||`` (or its square), summed over valid steps.

    Args:
        pred_pos: [..., T, >=2] predicted positions (only channels 0, 1 are used).
        target: [..., T, >=2], broadcastable.
        mask: [..., T] bool, broadcastable.

    Returns:
        [...] summed error.
    """
    diff = pred_pos[..., 0:2] - target[..., 0:2]
    sq = (diff * diff).sum(dim=-1)
    if squared:
        return _masked_sum(sq, mask)
    # sqrt has an infinite derivative at 0: a (rare) exact hit would give nan gradients; the tiny floor
    # changes the value by < 1e-6 m only there.
    return _masked_sum(torch.sqrt(sq.clamp_min(1e-12)), mask)


def velocity_l1(pred_vel: Tensor, target_vel: Tensor, mask: Tensor) -> Tensor:
    """``|vx_hat - vx| + |vy_hat - vy|``, summed over valid steps.

    Args:
        pred_vel: [..., T, 2] predicted velocities (MTR: channels 5, 6 of the prediction).
        target_vel: [..., T, 2], broadcastable (``batch.target[..., 2:4]``).
        mask: [..., T] bool, broadcastable.

    Returns:
        [...] summed L1 error.
    """
    return _masked_sum((pred_vel - target_vel).abs().sum(dim=-1), mask)


def mean_l2_distance(pred_pos: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """ADE: mean over valid steps of ``||mu - y||`` (0 where no step is valid). No gradient.

    Args:
        pred_pos: [..., T, >=2]; target: [..., T, >=2]; mask: [..., T] bool (broadcastable).

    Returns:
        [...] mean L2 error in the units of the positions (metres).
    """
    with torch.no_grad():
        diff = pred_pos[..., 0:2].detach() - target[..., 0:2]
        err = torch.linalg.vector_norm(diff, dim=-1)
        count = mask.sum(dim=-1).clamp_min(1)
        return _masked_sum(err, mask) / count
