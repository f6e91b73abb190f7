"""The fused Gaussian-terms kernels behind `regression.gaussian_terms` (docs/method.md §2).

Two autograd Functions compute the bivariate Gaussian NLL, the velocity L1 and the detached L2 sum over the
valid steps with a hand-written backward, from one read of the predictions:

- `NativeGaussianTerms`: one compiled loop on the CPU (`unitraj_awta/losses/native/gaussian_terms.c`),
  over one or several same-shaped predictions (decoder layers) in one call;
- `FusedGaussianTerms`: the same in PyTorch, block by block so that the intermediates stay in cache
  (any device; the reference the compiled loop is tested against, and the fallback without a compiler).

`regression` picks one (`regression.gaussian_terms`); the clip ranges of the NLL are defined here.
"""

from __future__ import annotations

from typing import Any

import torch
from torch.autograd.function import once_differentiable

from unitraj_awta.losses import native

Tensor = torch.Tensor

LOG_STD_MIN, LOG_STD_MAX = -1.609, 5.0  # sigma in [0.2, 148] m
RHO_LIMIT = 0.5


class NativeGaussianTerms(torch.autograd.Function):
    """`FusedGaussianTerms` as one compiled loop (`unitraj_awta/losses/native/gaussian_terms.c`), over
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
        opts: dict[str, Any] = {"dtype": preds[0].dtype, "device": preds[0].device}
        nll = torch.empty((L, A, S), **opts)
        vel = torch.empty((L, A, S), **opts) if velocity else None
        dist = torch.empty((L, A, S), **opts) if distance else None
        units = []
        lib = native.library(preds[0].dtype)
        assert lib is not None  # the caller checked `regression._native_ok`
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
        assert lib is not None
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


class FusedGaussianTerms(torch.autograd.Function):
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
        opts: dict[str, Any] = {"dtype": pred.dtype, "device": pred.device}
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
                    assert dist is not None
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
                    assert vel_sum is not None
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
        g_vel_rows = g_vel.reshape(-1, 1) if ctx.velocity else None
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
            if g_vel_rows is not None:
                torch.mul(gb[5:7], g_vel_rows[b0 * steps: b1 * steps], out=sb[5:7])
            _channels_last(scaled[:, :n], eye, grad[b0 * row: b1 * row])
        return grad.view(shape), None, None, None, None
