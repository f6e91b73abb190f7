"""Per-hypothesis regression losses, summed over the valid steps (docs/method.md §2).

Every function works on any leading dimensions that broadcast: for K hypotheses pass
``pred: [B, K, T, C]`` with ``target: [B, 1, T, 2]`` and ``mask: [B, 1, T]`` and get ``[B, K]`` in one
batched computation (no loop over modes); for MTR's dense future pass ``[B, N, T, C]`` with
``[B, N, T, 2]`` and get ``[B, N]``. Invalid steps contribute exactly 0 (value and gradient) for finite
inputs. The Gaussian NLL runs through a fused autograd Function with a hand-written backward
(`gaussian_kernels`: the compiled CPU loop where it applies, else the blocked PyTorch one);
`_gaussian_nll_autograd` is the same formula through plain autograd.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from unitraj_awta.losses import gaussian_kernels as kernels
from unitraj_awta.losses import native

Tensor = torch.Tensor


def _masked_sum(x: Tensor, mask: Tensor) -> Tensor:
    """Sum of `x` [..., T] over the valid steps of `mask` [..., T] (bool, broadcastable)."""
    # where, not a product: a value at an invalid step can never leak in (not even 0 * inf = nan).
    return torch.where(mask if mask.dtype == torch.bool else mask != 0, x, x.new_zeros(())).sum(dim=-1)


def gaussian_nll(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Bivariate Gaussian NLL of the official code, summed over valid steps.

    ``log sx + log sy + 0.5 log(1 - r^2) + (dx^2/sx^2 + dy^2/sy^2 - 2 r dx dy/(sx sy)) / (2 (1 - r^2))``
    with ``d = target - mu``, log sigma clipped to [-1.609, 5.0], rho to [-0.5, 0.5], no log(2 pi).
    Gradients as torch.clamp gives them (zero outside the clip range).

    Args:
        pred: [..., T, >=5] (mu_x, mu_y, log_sigma_x, log_sigma_y, rho, ...).
        target: [..., T, >=2] (x, y, ...), broadcastable to `pred`; a constant (no gradient to it).
        mask: [..., T] bool valid steps, broadcastable.

    Returns:
        [...] NLL summed over the valid steps.
    """
    return gaussian_terms(pred, target, mask)[0]


def gaussian_nll_and_velocity_l1(pred: Tensor, target: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """`gaussian_nll` and `velocity_l1` (channels 5, 6 against target channels 2, 3) in one fused pass.

    Args:
        pred: [..., T, >=7] (mu_x, mu_y, log_sigma_x, log_sigma_y, rho, vx, vy, ...).
        target: [..., T, >=4] (x, y, vx, vy, ...), broadcastable; a constant.
        mask: [..., T] bool, broadcastable.

    Returns:
        (nll [...], velocity L1 [...]), each summed over the valid steps.
    """
    nll, vel, _ = gaussian_terms(pred, target, mask, velocity=True)
    assert vel is not None  # velocity=True
    return nll, vel


def gaussian_terms(pred: Tensor, target: Tensor, mask: Tensor, *, velocity: bool = False,
                   distance: bool = False) -> tuple[Tensor, Tensor | None, Tensor | None]:
    """The per-hypothesis terms of the objective from one read of `pred`.

    Args:
        pred: [..., T, C], C >= 5 (>= 7 with `velocity`).
        target: [..., T, >=2] (>= 4 with `velocity`), broadcastable to `pred`; a constant.
        mask: [..., T] bool, broadcastable.
        velocity: also return the velocity L1 (differentiable).
        distance: also return ``sum_t m_t ||mu_t - y_t||`` (detached: the ADE numerator of the assignment).

    Returns:
        (nll [...], velocity L1 [...] or None, L2 sum [...] or None), sums over the valid steps.
    """
    if pred.shape[-1] < (7 if velocity else 5) or target.shape[-1] < (4 if velocity else 2):
        raise ValueError(f"pred / target have {pred.shape[-1]} / {target.shape[-1]} channels; need >= 5 / 2, "
                         "or >= 7 / 4 with velocity")
    mask = mask if mask.dtype == torch.bool else mask != 0
    if target.dtype != pred.dtype:
        target = target.to(pred.dtype)
    if _fusable(pred, target, mask):
        if _native_ok(pred):
            nll, vel, dist = (x if x.dim() == 0 else x[0]
                              for x in kernels.NativeGaussianTerms.apply(target, mask, velocity, distance, pred))
        else:
            nll, vel, dist = kernels.FusedGaussianTerms.apply(pred, target, mask, velocity, distance)
        return nll, vel if velocity else None, dist if distance else None
    # fallback (a target that needs gradients, or a mask / target wider than pred): plain autograd
    nll = _gaussian_nll_autograd(pred, target, mask)
    vel = velocity_l1(pred[..., 5:7], target[..., 2:4], mask) if velocity else None
    dist = None
    if distance:
        with torch.no_grad():
            dist = _masked_sum(torch.linalg.vector_norm(pred[..., 0:2] - target[..., 0:2], dim=-1), mask)
    return nll, vel, dist


def _fusable(pred: Tensor, target: Tensor, mask: Tensor) -> bool:
    """The fused kernel differentiates w.r.t. `pred` only and needs target / mask to broadcast to it."""
    if target.requires_grad or not pred.is_floating_point():
        return False
    lead = tuple(pred.shape[:-1])
    try:
        return torch.broadcast_shapes(lead, tuple(target.shape[:-1]), tuple(mask.shape)) == lead
    except RuntimeError:
        return False


def _gaussian_nll_autograd(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """`gaussian_nll` through plain autograd (the reference the fused kernel is tested against)."""
    log_sx = pred[..., 2].clamp(kernels.LOG_STD_MIN, kernels.LOG_STD_MAX)
    log_sy = pred[..., 3].clamp(kernels.LOG_STD_MIN, kernels.LOG_STD_MAX)
    rho = pred[..., 4].clamp(-kernels.RHO_LIMIT, kernels.RHO_LIMIT)
    zx = (target[..., 0] - pred[..., 0]) * torch.exp(-log_sx)  # dx / sigma_x
    zy = (target[..., 1] - pred[..., 1]) * torch.exp(-log_sy)
    one_m_r2 = 1.0 - rho * rho
    nll = (log_sx + log_sy + 0.5 * torch.log(one_m_r2)
           + (zx * zx + zy * zy - 2.0 * rho * zx * zy) / (2.0 * one_m_r2))
    return _masked_sum(nll, mask)


def _native_ok(pred: Tensor) -> bool:
    """The compiled CPU kernel takes float32 / float64 CPU tensors with at most 2 leading dimensions."""
    return (pred.device.type == "cpu" and pred.dtype in (torch.float32, torch.float64) and 2 <= pred.dim() <= 4
            and native.library(pred.dtype) is not None)


def gaussian_terms_layers(preds: Sequence[Tensor], target: Tensor, mask: Tensor, *, velocity: bool = False,
                          distance: bool = False) -> tuple[Tensor, Tensor | None, Tensor | None]:
    """`gaussian_terms` of L same-shaped predictions (e.g. decoder layers) stacked: [L, ...] each.

    One call of the compiled kernel for all of them where it applies, else one `gaussian_terms` each.
    """
    preds = list(preds)
    if not preds:
        raise ValueError("gaussian_terms_layers needs at least one prediction")
    mask = mask if mask.dtype == torch.bool else mask != 0
    if target.dtype != preds[0].dtype:
        target = target.to(preds[0].dtype)
    same = all(p.shape == preds[0].shape and p.dtype == preds[0].dtype for p in preds)
    if (same and preds[0].shape[-1] >= (7 if velocity else 5) and target.shape[-1] >= (4 if velocity else 2)
            and _fusable(preds[0], target, mask) and _native_ok(preds[0])):
        nll, vel, dist = kernels.NativeGaussianTerms.apply(target, mask, velocity, distance, *preds)
        return nll, vel if velocity else None, dist if distance else None
    terms = [gaussian_terms(p, target, mask, velocity=velocity, distance=distance) for p in preds]
    return tuple(None if t[0] is None else torch.stack(list(t)) for t in zip(*terms))  # type: ignore[return-value]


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
