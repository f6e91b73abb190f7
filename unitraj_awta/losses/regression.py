"""Per-hypothesis regression losses, summed over the valid steps (docs/method.md §2).

Every function works on any leading dimensions that broadcast: for K hypotheses pass
``pred: [B, K, T, C]`` with ``target: [B, 1, T, 2]`` and ``mask: [B, 1, T]`` and get ``[B, K]`` in one
batched computation (no loop over modes); for MTR's dense future pass ``[B, N, T, C]`` with
``[B, N, T, 2]`` and get ``[B, N]``. Invalid steps contribute exactly 0 (value and gradient) for finite
inputs. The Gaussian NLL runs through a fused autograd Function (hand-written backward, see
`_FusedGaussianTerms`); `_gaussian_nll_autograd` is the same formula through plain autograd.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch.autograd.function import once_differentiable

from unitraj_awta.losses import native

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
        if _native_ok(pred):
            nll, vel, dist = (x if x.dim() == 0 else x[0]
                              for x in _NativeGaussianTerms.apply(target, mask, velocity, distance, pred))
        else:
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


def _native_ok(pred: Tensor) -> bool:
    """The compiled CPU kernel takes float32 / float64 CPU tensors with at most 2 leading dimensions."""
    return (pred.device.type == "cpu" and pred.dtype in (torch.float32, torch.float64) and 2 <= pred.dim() <= 4
            and native.library(pred.dtype) is not None)


class _NativeGaussianTerms(torch.autograd.Function):
    """`_FusedGaussianTerms` as one compiled loop (`unitraj_awta/losses/native/gaussian_terms.c`), over
    one or several same-shaped predictions (e.g. MTR's decoder layers) in one call.

    Forward reads each hypothesis' T steps once, de-interleaves them into a small buffer, computes the
    NLL, the velocity L1 and the distance sums with the per-step gradient of every channel (for an
    upstream gradient of 1) in one vectorised pass, and writes that unit gradient interleaved, [..., T, C].
    Backward is one pass: the unit gradient times each hypothesis' upstream gradient. The predictions are
    read once and the gradient written once, plus one pass over the saved unit gradient.
    Outputs are stacked over the predictions: [L, ...].
    """

    @staticmethod
    def forward(ctx, target: Tensor, mask: Tensor, velocity: bool, distance: bool, *preds: Tensor):
        shape = preds[0].shape
        T, C = shape[-2], shape[-1]
        L = len(preds)
        pad = (1,) * (4 - len(shape))
        A, S = (pad + tuple(shape))[0:2]  # [A, S, T, C]
        t_ch = 4 if velocity else 2
        tgt = target[..., :t_ch]
        tgt = tgt.reshape((1,) * (4 - tgt.dim()) + tuple(tgt.shape)).expand(A, S, T, t_ch)
        m = mask.to(preds[0].dtype)
        m = m.reshape((1,) * (3 - m.dim()) + tuple(m.shape)).expand(A, S, T)
        opts = {"dtype": preds[0].dtype, "device": preds[0].device}
        nll = torch.empty((L, A, S), **opts)
        vel = torch.empty((L, A, S), **opts) if velocity else None
        dist = torch.empty((L, A, S), **opts) if distance else None
        units = []
        lib = native.library(preds[0].dtype)
        ts, ms = tgt.stride(), m.stride()
        for li, pred in enumerate(preds):
            p = pred.detach().contiguous()
            unit = torch.empty((A, S, T, C), **opts)
            outs = [None if x is None else x[li].data_ptr() for x in (nll, vel, dist)]

            def run(a0: int, a1: int, p=p, unit=unit, outs=outs) -> None:
                lib.gaussian_forward(p.data_ptr(), S, T, C, tgt.data_ptr(), ts[0], ts[1], ts[2], ts[3],
                                     m.data_ptr(), ms[0], ms[1], ms[2], int(velocity), a0, a1,
                                     *outs, unit.data_ptr())

            native.run_split(run, A, S * T)
            units.append(unit)
        ctx.save_for_backward(*units)
        ctx.shape, ctx.velocity = shape, velocity
        lead = (L, *shape[:-2])
        empty = nll.new_zeros(())
        res = (nll.reshape(lead), empty if vel is None else vel.reshape(lead),
               empty if dist is None else dist.reshape(lead))
        if dist is not None:
            ctx.mark_non_differentiable(res[2])
        return res

    @staticmethod
    @once_differentiable
    def backward(ctx, g_nll: Tensor, g_vel: Tensor, g_dist: Tensor):
        units = ctx.saved_tensors
        A, S, T, C = units[0].shape
        L = len(units)
        lib = native.library(units[0].dtype)
        lead = (L, A * S)
        gn = g_nll.to(units[0].dtype).expand(L, *ctx.shape[:-2]).reshape(lead).contiguous()
        gv = g_vel.to(units[0].dtype).expand(L, *ctx.shape[:-2]).reshape(lead).contiguous() if ctx.velocity else None
        grads = []
        for li, unit in enumerate(units):
            grad = torch.empty_like(unit)  # not in place: gradcheck and retain_graph backward more than once
            gn_l, gv_l = gn[li], None if gv is None else gv[li]

            def run(r0: int, r1: int, unit=unit, grad=grad, gn_l=gn_l, gv_l=gv_l) -> None:
                lib.gaussian_backward(unit.data_ptr(), T, C, gn_l.data_ptr(),
                                      None if gv_l is None else gv_l.data_ptr(), r0, r1, grad.data_ptr())

            native.run_split(run, A * S, T)
            grads.append(grad.view(ctx.shape))
        return (None, None, None, None, *grads)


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
        nll, vel, dist = _NativeGaussianTerms.apply(target, mask, velocity, distance, *preds)
        return nll, vel if velocity else None, dist if distance else None
    terms = [gaussian_terms(p, target, mask, velocity=velocity, distance=distance) for p in preds]
    return tuple(None if t[0] is None else torch.stack(list(t)) for t in zip(*terms))  # type: ignore[return-value]


#: Elements (steps x hypotheses) per block of the fused kernel: its ~20 block-sized buffers stay in a
#: core's L2 cache (~2 MiB here), where an elementwise pass runs ~4x faster than from main memory.
BLOCK_ELEMENTS = 131072


def _exact_matmul(x: Tensor) -> bool:
    """Whether an identity matmul reproduces `x` bit for bit: CPU at full fp32 precision (TF32 / bf16
    matmul modes would round), and only finite values (0 * inf = nan would spread to other channels)."""
    return x.device.type == "cpu" and (x.dtype == torch.float64 or torch.get_float32_matmul_precision() == "highest")


def _channels_first(x: Tensor, eye: Tensor | None, out: Tensor) -> Tensor:
    """[n, C] -> its first ``out.shape[0]`` channels as [c, n] in `out`.

    On the CPU a transposing copy with a 5- or 7-wide inner dimension is slow (~7 ns per float); the
    same transposition as a product with the identity runs in the BLAS kernel's packing at ~2 ns.
    """
    if eye is not None:
        return torch.mm(eye, x.t(), out=out)
    return out.copy_(x[:, : out.shape[0]].t())


def _channels_last(cf: Tensor, eye: Tensor | None, out: Tensor) -> Tensor:
    """[c, n] -> [n, C] in `out` (channels beyond c zero)."""
    if eye is not None:
        return torch.mm(cf.t(), eye, out=out)
    out[:, : cf.shape[0]].copy_(cf.t())
    if out.shape[1] > cf.shape[0]:
        out[:, cf.shape[0]:].zero_()
    return out


class _FusedGaussianTerms(torch.autograd.Function):
    """Gaussian NLL (+ velocity L1, + detached L2 sum) over valid steps, with a hand-written backward.

    Why: through autograd the NLL is ~50 elementwise kernels over [..., T] tensors, each a trip through
    main memory, plus full-size zero-filled gradients of the channel slices. Here the work runs block by
    block over the first dimension (`BLOCK_ELEMENTS` steps a block) so every intermediate stays in cache:
    a block is de-interleaved into channel-first form once, the value terms and the per-step gradient of
    every channel (for an upstream gradient of 1) are computed from the same intermediates while they are
    in cache, and the gradient is kept channel-first. Backward only scales each row by its upstream
    gradient and interleaves it back: pred is read once and its gradient written once.

    Derivatives, with z = (y - mu) / sigma, s = 1 - r^2, Q = zx^2 + zy^2 - 2 r zx zy, H = m / s and
    U = (r zy - zx) H, V = (r zx - zy) H:
        dL/dmu_x = U / sigma_x      dL/dlog_sigma_x = m + zx U      dL/dr = (r (Q / s - 1) - zx zy) H
    (symmetric in y), zero where a clip is active (as torch.clamp); dVEL/dv_hat = sign(v_hat - v) m.
    """

    @staticmethod
    def forward(ctx, pred: Tensor, target: Tensor, mask: Tensor, velocity: bool, distance: bool):
        shape = pred.shape
        C = shape[-1]
        n_ch, t_ch = (7, 4) if velocity else (5, 2)
        opts = {"dtype": pred.dtype, "device": pred.device}
        p = pred.detach()
        p = p if p.dim() >= 3 else p.reshape(1, *shape)
        tgt = target[..., :t_ch]
        tgt = tgt.reshape((1,) * (p.dim() - tgt.dim()) + tuple(tgt.shape))
        m = mask.to(pred.dtype).reshape((1,) * (p.dim() - 1 - mask.dim()) + tuple(mask.shape))
        p = p.contiguous()
        lead = p.shape[:-1]  # [R, ..., T]
        R = lead[0]
        row = p[0].numel() // C  # steps of one row of the first dimension
        # CPU: blocks whose intermediates stay in cache; a GPU takes the tensor as one block (fewer launches)
        rows = max(1, min(R, BLOCK_ELEMENTS // max(row, 1))) if p.device.type == "cpu" else R
        out_shape = lead[:-1]
        nll_sum = torch.empty(out_shape, **opts)
        vel_sum = torch.empty(out_shape, **opts) if velocity else None
        dist = torch.empty(out_shape, **opts) if distance else None
        grad_cf = torch.empty((n_ch, R * row), **opts)  # per-step gradient for an upstream gradient of 1
        exact = _exact_matmul(p)
        eye_p = torch.eye(C, **opts)[:n_ch] if exact else None
        eye_t = torch.eye(tgt.shape[-1], **opts)[:t_ch] if exact else None
        n_full = rows * row
        # block workspaces, reused by every block (out= keeps them allocated once)
        ws = {k: torch.empty((c, n_full), **opts) for k, c in
              (("x", n_ch), ("e", 2), ("z", 2), ("sq", 2), ("uv", 2), ("keep", 3))}
        wn = {k: torch.empty(n_full, **opts) for k in ("r", "s", "inv", "zz", "q", "h", "t")}
        ws_t = torch.empty((t_ch, rows * (tgt[0].numel() // tgt.shape[-1])), **opts)
        with torch.no_grad():
            for b0 in range(0, R, rows):
                b1 = min(R, b0 + rows)
                nb = b1 - b0
                n = nb * row
                blk = (n_ch, nb, *lead[1:])
                x = _channels_first(p[b0:b1].reshape(n, C), eye_p, ws["x"][:, :n]).view(blk)
                tb = tgt[b0:b1] if tgt.shape[0] == R else tgt
                tn = tb.numel() // tb.shape[-1]
                tc = _channels_first(tb.reshape(tn, tb.shape[-1]), eye_t, ws_t[:, :tn]).view(t_ch, *tb.shape[:-1])
                mb = m[b0:b1] if m.shape[0] == R else m
                sl = (slice(None), slice(0, n))
                e, z, sq, uv, keep = (ws[k][sl].view(c, *blk[1:]) for k, c in
                                      (("e", 2), ("z", 2), ("sq", 2), ("uv", 2), ("keep", 3)))
                r, s, inv, zz, q, h, t = (wn[k][:n].view(blk[1:]) for k in ("r", "s", "inv", "zz", "q", "h", "t"))
                ls = x[2:4]
                torch.clamp(ls, LOG_STD_MIN, LOG_STD_MAX, out=e)  # log sigma (clipped), then 1 / sigma below
                torch.eq(e, ls, out=keep[0:2])  # 1 where the clip is the identity (the gradient passes)
                torch.clamp(x[4], -RHO_LIMIT, RHO_LIMIT, out=r)
                torch.eq(r, x[4], out=keep[2])
                torch.add(e[0], e[1], out=t)  # log sigma_x + log sigma_y
                e.neg_().exp_()
                torch.sub(tc[0:2], x[0:2], out=z)  # y - mu
                if distance:
                    torch.mul(z, z, out=sq)
                    torch.add(sq[0], sq[1], out=q).sqrt_().mul_(mb)
                    torch.sum(q, dim=-1, out=dist[b0:b1])
                z.mul_(e)  # (y - mu) / sigma
                torch.addcmul(torch.ones((), **opts), r, r, value=-1.0, out=s)  # 1 - r^2
                torch.reciprocal(s, out=inv)
                torch.mul(z[0], z[1], out=zz)
                torch.mul(z, z, out=sq)
                torch.add(sq[0], sq[1], out=q).addcmul_(r, zz, value=-2.0)  # Q
                t.add_(s.log_(), alpha=0.5).addcmul_(q, inv, value=0.5).mul_(mb)
                torch.sum(t, dim=-1, out=nll_sum[b0:b1])
                # gradient of every channel for an upstream gradient of 1, written channel-first
                gb = grad_cf[:, b0 * row: b1 * row].view(blk)
                torch.mul(inv, mb, out=h)  # H
                torch.mul(z.flip(0), r, out=uv).sub_(z).mul_(h)  # [U, V]
                torch.mul(uv, e, out=gb[0:2])
                torch.addcmul(mb.expand_as(h), z, uv, out=gb[2:4])
                g_r = torch.mul(q, inv, out=gb[4]).sub_(1.0).mul_(r)  # r (Q / s - 1)
                torch.sub(g_r, zz, out=g_r).mul_(h)
                gb[2:5].mul_(keep)
                if velocity:
                    dv = torch.sub(x[5:7], tc[2:4], out=x[5:7])  # v_hat - v
                    torch.sign(dv, out=gb[5:7]).mul_(mb)
                    torch.add(*dv.abs_(), out=t).mul_(mb)
                    torch.sum(t, dim=-1, out=vel_sum[b0:b1])
        ctx.save_for_backward(grad_cf)
        ctx.shape, ctx.velocity, ctx.rows, ctx.row, ctx.exact = shape, velocity, rows, row, exact
        nll_sum = nll_sum.reshape(shape[:-2])
        empty = nll_sum.new_zeros(())
        vel_out = empty if vel_sum is None else vel_sum.reshape(shape[:-2])
        dist_out = empty if dist is None else dist.reshape(shape[:-2])
        if dist is not None:
            ctx.mark_non_differentiable(dist_out)
        return nll_sum, vel_out, dist_out

    @staticmethod
    @once_differentiable
    def backward(ctx, g_nll: Tensor, g_vel: Tensor, g_dist: Tensor):
        (grad_cf,) = ctx.saved_tensors
        shape, rows, row = ctx.shape, ctx.rows, ctx.row
        C = shape[-1]
        n_ch = grad_cf.shape[0]
        steps = row // shape[-2]  # upstream entries per row of the first dimension
        g_nll = g_nll.reshape(-1, 1)
        g_vel = g_vel.reshape(-1, 1) if ctx.velocity else None
        grad = torch.empty((grad_cf.shape[1], C), dtype=grad_cf.dtype, device=grad_cf.device)
        eye = torch.eye(C, dtype=grad_cf.dtype, device=grad_cf.device)[:n_ch] if ctx.exact else None
        R = grad_cf.shape[1] // row
        scaled = torch.empty((n_ch, rows * row), dtype=grad_cf.dtype, device=grad_cf.device)
        for b0 in range(0, R, rows):
            b1 = min(R, b0 + rows)
            n = (b1 - b0) * row
            gb = grad_cf[:, b0 * row: b1 * row].view(n_ch, -1, shape[-2])  # [c, rows x steps, T]
            sb = scaled[:, :n].view_as(gb)
            torch.mul(gb[0:5], g_nll[b0 * steps: b1 * steps], out=sb[0:5])
            if g_vel is not None:
                torch.mul(gb[5:7], g_vel[b0 * steps: b1 * steps], out=sb[5:7])
            _channels_last(scaled[:, :n], eye, grad[b0 * row: b1 * row])
        return grad.view(shape), None, None, None, None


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
