"""Per-hypothesis regression losses: hand values, and the fused NLL kernel against plain autograd."""

import math

import pytest
import torch

from unitraj_awta.losses.regression import (
    _gaussian_nll_autograd,
    gaussian_nll,
    gaussian_nll_and_velocity_l1,
    gaussian_terms,
    l2,
    mean_l2_distance,
    velocity_l1,
)


def step(mu=(0.0, 0.0), log_sigma=(0.0, 0.0), rho=0.0, extra=()):
    return torch.tensor([[[*mu, *log_sigma, rho, *extra]]], dtype=torch.float64)  # [1, 1(T), C]


def test_nll_hand_values():
    y = torch.tensor([[[1.0, 2.0]]], dtype=torch.float64)
    m = torch.ones(1, 1, dtype=torch.bool)
    assert gaussian_nll(step(), y, m).item() == pytest.approx(2.5)  # (1 + 4) / 2, no log(2 pi)
    # sigma_x = e, rho = 0.5, y = (e, 0): zx = 1, zy = 0 -> 1 + 0 + 0.5 ln 0.75 + 1 / (2 * 0.75)
    v = gaussian_nll(step(log_sigma=(1.0, 0.0), rho=0.5), torch.tensor([[[math.e, 0.0]]], dtype=torch.float64), m)
    assert v.item() == pytest.approx(1 + 0.5 * math.log(0.75) + 1 / 1.5)
    # clips: log sigma 9 -> 5, -9 -> -1.609, rho 0.9 -> 0.5
    c = gaussian_nll(step(log_sigma=(9.0, -9.0), rho=0.9), torch.zeros(1, 1, 2, dtype=torch.float64), m)
    assert c.item() == pytest.approx(5.0 - 1.609 + 0.5 * math.log(0.75))


def test_l2_and_velocity_hand_values():
    p = torch.tensor([[[3.0, 4.0, 0, 0, 0, 1.0, -1.0], [0.0, 0.0, 0, 0, 0, 0.0, 0.0]]])  # [1, T=2, 7]
    y = torch.tensor([[[0.0, 0.0, 0.5, 0.5], [1.0, 0.0, 9.0, 9.0]]])
    m = torch.tensor([[True, False]])
    assert l2(p, y, m).item() == pytest.approx(5.0)
    assert l2(p, y, m, squared=True).item() == pytest.approx(25.0)
    assert velocity_l1(p[..., 5:7], y[..., 2:4], m).item() == pytest.approx(2.0)
    assert mean_l2_distance(p, y, torch.tensor([[True, True]])).item() == pytest.approx(3.0)  # (5 + 1) / 2
    assert mean_l2_distance(p, y, torch.tensor([[False, False]])).item() == 0.0


def random_case(B=4, K=6, T=20, C=5, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    p = torch.randn(B, K, T, C, generator=g, dtype=dtype) * 3  # log sigma beyond both clips, rho beyond 0.5
    y = torch.randn(B, 1, T, 4, generator=g, dtype=dtype) * 3
    m = torch.rand(B, 1, T, generator=g) > 0.25
    return p.requires_grad_(), y, m


@pytest.mark.parametrize("C", [5, 7])
def test_fused_matches_autograd_reference(C):
    p, y, m = random_case(C=C)
    w1, w2 = torch.randn(4, 6, dtype=torch.float64), torch.randn(4, 6, dtype=torch.float64)
    nll, vel, dist = gaussian_terms(p, y, m, velocity=C == 7, distance=True)
    ref = _gaussian_nll_autograd(p, y, m)
    torch.testing.assert_close(nll, ref, rtol=1e-12, atol=1e-10)
    err = torch.linalg.vector_norm(p[..., :2].detach() - y[..., :2], dim=-1)
    torch.testing.assert_close(dist, (err * m).sum(-1), rtol=1e-12, atol=1e-10)
    assert not dist.requires_grad
    out, out_ref = (nll * w1).sum(), (ref * w1).sum()
    if C == 7:
        vref = velocity_l1(p[..., 5:7], y[..., 2:4], m)
        torch.testing.assert_close(vel, vref, rtol=1e-12, atol=1e-10)
        out, out_ref = out + (vel * w2).sum(), out_ref + (vref * w2).sum()
    (g,) = torch.autograd.grad(out, p)
    (g_ref,) = torch.autograd.grad(out_ref, p)
    torch.testing.assert_close(g, g_ref, rtol=1e-10, atol=1e-12)
    assert (g[..., 2:5] == 0).any()  # some entries are clipped: their gradient is exactly zero


@pytest.mark.parametrize("native", ["1", "0"])  # the compiled kernel, and the PyTorch one (GPU, no compiler)
def test_fused_gradcheck_inside_the_clips(native, monkeypatch):
    monkeypatch.setenv("UNITRAJ_AWTA_NATIVE", native)
    g = torch.Generator().manual_seed(3)
    p = torch.randn(2, 3, 5, 7, generator=g, dtype=torch.float64)
    p[..., 2:4] = p[..., 2:4].clamp(-1.0, 4.0)
    p[..., 4] = p[..., 4].clamp(-0.4, 0.4)
    p[..., 5:7] += 0.3  # keep |v_hat - v| away from the kink at 0
    y = torch.randn(2, 1, 5, 4, generator=g, dtype=torch.float64)
    m = torch.rand(2, 1, 5, generator=g) > 0.3
    p.requires_grad_()
    assert torch.autograd.gradcheck(lambda x: gaussian_nll_and_velocity_l1(x, y, m), (p,))


def test_float32_and_broadcasting_and_masks():
    p, y, m = random_case(dtype=torch.float32, C=7)
    nll, vel = gaussian_nll_and_velocity_l1(p, y, m)
    torch.testing.assert_close(nll, _gaussian_nll_autograd(p, y, m), rtol=1e-5, atol=1e-4)
    # a float mask behaves as the bool mask
    torch.testing.assert_close(gaussian_nll(p, y, m.double()), nll)
    # invalid steps contribute nothing, whatever the target holds there
    y2 = y.clone()
    y2[~m.expand(4, 1, 20)] = 1e6
    torch.testing.assert_close(gaussian_nll(p, y2, m), nll)
    (g,) = torch.autograd.grad(gaussian_nll(p, y2, m).sum(), p)
    assert (g.permute(3, 0, 1, 2)[:, ~m.expand(4, 6, 20)] == 0).all()


def test_target_with_gradient_falls_back_to_autograd():
    p, y, m = random_case()
    y.requires_grad_()
    (gy,) = torch.autograd.grad(gaussian_nll(p, y, m).sum(), y)
    assert gy.abs().sum() > 0


def test_too_few_channels():
    p, y, m = random_case(C=5)
    with pytest.raises(ValueError):
        gaussian_nll_and_velocity_l1(p, y, m)


def test_nll_only_on_seven_channels_and_non_contiguous_input():
    p, y, m = random_case(C=7)
    base = p.detach().permute(1, 0, 2, 3).contiguous().permute(1, 0, 2, 3).requires_grad_()  # non-contiguous
    assert not base.is_contiguous()
    (g,) = torch.autograd.grad(gaussian_nll(base, y, m).sum(), base)
    (g_ref,) = torch.autograd.grad(_gaussian_nll_autograd(base, y, m).sum(), base)
    torch.testing.assert_close(g, g_ref, rtol=1e-10, atol=1e-12)
    assert (g[..., 5:] == 0).all()


def test_native_kernel_matches_block_kernel_and_backward_twice(monkeypatch):
    from unitraj_awta.losses import gaussian_kernels, native, regression

    if native.library(torch.float32) is None:
        pytest.skip("no C compiler: the PyTorch implementation is the one in use")
    g = torch.Generator().manual_seed(5)
    for C, vel in ((5, False), (7, True), (7, False), (8, True)):
        p = (torch.randn(3, 4, 11, C, generator=g) * 3).requires_grad_()
        y = torch.randn(3, 1, 11, 4, generator=g) * 3
        m = torch.rand(3, 1, 11, generator=g) > 0.3
        w1, w2 = torch.randn(3, 4, generator=g), torch.randn(3, 4, generator=g)
        outs = {}
        for name in ("native", "block"):
            if name == "native":
                nll, v, d = (x if x.dim() == 0 else x[0] for x in gaussian_kernels.NativeGaussianTerms.apply(y, m, vel, True, p))
            else:
                nll, v, d = gaussian_kernels.FusedGaussianTerms.apply(p, y, m, vel, True)
            loss = (nll * w1).sum() + ((v * w2).sum() if vel else 0)
            (gp,) = torch.autograd.grad(loss, p)
            outs[name] = (nll, v, d, gp)
        for a, b in zip(outs["native"], outs["block"]):
            torch.testing.assert_close(a, b, rtol=2e-6, atol=1e-5)
        assert (outs["native"][3][..., 5 if not vel else 7:] == 0).all()
    p = torch.randn(2, 3, 10, 5, requires_grad=True)
    loss = gaussian_nll(p, torch.randn(2, 1, 10, 2), torch.ones(2, 1, 10, dtype=torch.bool)).sum()
    loss.backward(retain_graph=True)
    first = p.grad.clone()
    loss.backward()  # a second backward through the same graph gives the same gradient again
    torch.testing.assert_close(p.grad, 2 * first)
    # disabled by the environment: the PyTorch implementation, same values
    monkeypatch.setenv("UNITRAJ_AWTA_NATIVE", "0")
    assert not regression._native_ok(p)


def test_native_kernel_is_used_and_threads_give_the_same_numbers():
    from unitraj_awta.losses import native, regression

    if native.library(torch.float32) is None:
        pytest.skip("no C compiler")
    p = (torch.randn(64, 24, 60, 7) * 3).requires_grad_()  # 92k steps: split across threads
    y, m = torch.randn(64, 1, 60, 4), torch.rand(64, 1, 60) > 0.2
    assert regression._native_ok(p) and 64 * 24 * 60 >= native.PARALLEL_MIN_STEPS
    saved = torch.get_num_threads()
    res = []
    try:
        for n in (1, 2):
            torch.set_num_threads(n)
            nll, vel, _ = gaussian_terms(p, y, m, velocity=True)
            (gp,) = torch.autograd.grad(nll.sum() + 0.5 * vel.sum(), p)
            res.append((nll, vel, gp))
    finally:
        torch.set_num_threads(saved)
    for a, b in zip(*res):
        assert torch.equal(a, b)


def test_loading_the_native_kernel_keeps_subnormal_floats():
    # a shared library linked with -ffast-math would switch the process to flush-to-zero when loaded
    from unitraj_awta.losses import native

    torch.set_flush_denormal(False)  # the process's own mode (train.py's flush_denormal sets it on)
    native.library(torch.float32)
    native.library(torch.float64)
    tiny = torch.tensor([1e-40], dtype=torch.float32)  # subnormal in float32
    assert (tiny * 1.5).item() != 0.0
    assert torch.finfo(torch.float32).tiny > 1e-40
