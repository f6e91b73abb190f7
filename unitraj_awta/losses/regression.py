"""Per-hypothesis regression losses, summed over the valid steps (SPEC §2).

Every function works on any leading dimensions that broadcast: for K hypotheses pass
``pred: [B, K, T, C]`` with ``target: [B, 1, T, 2]`` and ``mask: [B, 1, T]`` and get ``[B, K]`` in one
batched computation (no loop over modes); for MTR's dense future pass ``[B, N, T, C]`` with
``[B, N, T, 2]`` and get ``[B, N]``. Invalid steps contribute exactly 0 (value and gradient) for finite
inputs. The Gaussian NLL runs through a fused autograd Function (hand-written backward, see
`_FusedGaussianTerms`); `_gaussian_nll_autograd` is the same formula through plain autograd.
"""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

Tensor = torch.Tensor

LOG_STD_MIN, LOG_STD_MAX = -1.609, 5.0  # sigma in [0.2, 148] m
RHO_LIMIT = 0.5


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
        nll, vel, dist = _FusedGaussianTerms.apply(pred, target, mask, velocity, distance)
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
    log_sx = pred[..., 2].clamp(LOG_STD_MIN, LOG_STD_MAX)
    log_sy = pred[..., 3].clamp(LOG_STD_MIN, LOG_STD_MAX)
    rho = pred[..., 4].clamp(-RHO_LIMIT, RHO_LIMIT)
    zx = (target[..., 0] - pred[..., 0]) * torch.exp(-log_sx)  # dx / sigma_x
    zy = (target[..., 1] - pred[..., 1]) * torch.exp(-log_sy)
    one_m_r2 = 1.0 - rho * rho
    nll = (log_sx + log_sy + 0.5 * torch.log(one_m_r2)
           + (zx * zx + zy * zy - 2.0 * rho * zx * zy) / (2.0 * one_m_r2))
    return _masked_sum(nll, mask)


class _FusedGaussianTerms(torch.autograd.Function):
    """Gaussian NLL (+ velocity L1, + detached L2 sum) over valid steps, with a hand-written backward.

    Why: through autograd the NLL is ~50 elementwise kernels, many on strided channel views (slow on CPU),
    and every channel slice adds a full-size zero-filled gradient. Here the channels are de-interleaved
    once into a channel-first copy, the work runs on contiguous [..., T] tensors mostly in place, and the
    backward writes the channel gradients into one channel-first buffer that is interleaved back into
    the [..., T, C] gradient with a single copy.

    Derivatives, with z = (y - mu) / sigma, s = 1 - r^2, Q = zx^2 + zy^2 - 2 r zx zy, H = g m / s and
    U = (r zy - zx) H, V = (r zx - zy) H:
        dL/dmu_x = U / sigma_x      dL/dlog_sigma_x = g + zx U      dL/dr = (r (Q / s - 1) - zx zy) H
    (symmetric in y), zero where a clip is active (as torch.clamp); dVEL/dv_hat = sign(v_hat - v) g_vel.
    """

    @staticmethod
    def forward(ctx, pred: Tensor, target: Tensor, mask: Tensor, velocity: bool, distance: bool):
        lead = pred.shape[:-1]
        n_ch = 7 if velocity else 5
        opts = {"dtype": pred.dtype, "device": pred.device}
        x = torch.empty((n_ch, *lead), **opts)
        x.copy_(pred.detach()[..., :n_ch].movedim(-1, 0))  # the one strided read of pred
        m = mask.to(x.dtype)  # float masks and keeps: bool operands take slow kernels on CPU
        tgt = target[..., 0:2].movedim(-1, 0)  # [2, ..., T] (x, y), broadcast over the hypotheses
        # (x, y) pairs are processed as one [2, ..., T] slab: half the kernels
        ls, rr = x[2:4], x[4]
        ab = ls.clamp(LOG_STD_MIN, LOG_STD_MAX)  # log sigma_x, log sigma_y
        r = rr.clamp(-RHO_LIMIT, RHO_LIMIT)
        keep = torch.empty((3, *lead), **opts)  # 1 where the clamp is the identity (gradient passes)
        torch.eq(ab, ls, out=keep[0:2])
        torch.eq(r, rr, out=keep[2])
        nll = ab[0] + ab[1]
        e = ab.neg_().exp_()  # 1 / sigma, in the buffer of ab
        z = torch.sub(tgt, x[0:2], out=x[0:2])  # y - mu, in the buffer of mu
        sq = z * z
        dist = torch.add(sq[0], sq[1]).sqrt_().mul_(m).sum(dim=-1) if distance else None
        z.mul_(e)  # (y - mu) / sigma
        s = torch.addcmul(torch.ones((), **opts), r, r, value=-1.0)
        inv_s = s.reciprocal()
        zxzy = z[0] * z[1]
        torch.mul(z, z, out=sq)
        quad = torch.add(sq[0], sq[1]).addcmul_(r, zxzy, value=-2.0)
        nll.add_(s.log_(), alpha=0.5).addcmul_(quad, inv_s, value=0.5)
        nll_sum = nll.mul_(m).sum(dim=-1)
        vel_sum = sign_v = None
        if velocity:
            dv = x[5:7].sub_(target[..., 2:4].movedim(-1, 0))  # [2, ..., T], v_hat - v
            sign_v = dv.sign()
            vel_sum = torch.add(*dv.abs_()).mul_(m).sum(dim=-1)
        ctx.save_for_backward(m, e, z, r, inv_s, zxzy, quad, keep, sign_v)
        ctx.shape, ctx.velocity = pred.shape, velocity
        empty = nll_sum.new_zeros(())
        if dist is not None:
            ctx.mark_non_differentiable(dist)
        return nll_sum, empty if vel_sum is None else vel_sum, empty if dist is None else dist

    @staticmethod
    @once_differentiable
    def backward(ctx, g_nll: Tensor, g_vel: Tensor, g_dist: Tensor):
        m, e, z, r, inv_s, zxzy, quad, keep, sign_v = ctx.saved_tensors
        shape = ctx.shape
        n_ch = 7 if ctx.velocity else 5
        G = g_nll[..., None] * m  # upstream gradient per valid step
        Hn = (G * inv_s).neg_()  # -H
        UV = torch.addcmul(z, r, z.flip(0), value=-1.0).mul_(Hn)  # [U, V] = [(r zy - zx) H, (r zx - zy) H]
        cf = torch.empty((n_ch, *shape[:-1]), dtype=G.dtype, device=G.device)  # channel-first gradient
        torch.mul(UV, e, out=cf[0:2])
        torch.addcmul(G, z, UV, out=cf[2:4])
        g_r = torch.mul(quad, inv_s, out=cf[4]).sub_(1.0).mul_(r)  # r (Q / s - 1)
        torch.sub(zxzy, g_r, out=g_r).mul_(Hn)  # (r (Q / s - 1) - zx zy) H
        cf[2:5].mul_(keep)  # zero where a clip is active
        if ctx.velocity:
            torch.mul(sign_v, g_vel[..., None] * m, out=cf[5:7])
        grad = torch.empty(shape, dtype=G.dtype, device=G.device)
        grad[..., :n_ch].copy_(cf.movedim(0, -1))  # the one interleaving write
        if shape[-1] > n_ch:
            grad[..., n_ch:].zero_()
        return grad, None, None, None, None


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
