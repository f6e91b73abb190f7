"""MultiHypothesisLoss against a straightforward per-mode / per-layer loop, plus its edge cases."""

import math

import pytest
import torch

from unitraj_awta.data.batch import random_batch
from unitraj_awta.losses import (
    WTA,
    AnnealedWTA,
    DivideAndConquerWTA,
    EvolvingWTA,
    MultiHypothesisLoss,
    Progress,
    RelaxedWTA,
)
from unitraj_awta.models.prediction import Prediction
from unitraj_awta.module import loss_inputs

PROG = Progress(epoch=4, step=1000, max_epochs=30)
METHOD = {"wta": WTA, "rwta": RelaxedWTA, "ewta": EvolvingWTA, "dac": DivideAndConquerWTA, "awta": AnnealedWTA}


def loss_of(fn, pred, batch, progress=None):
    """`fn` on a Prediction and a Batch, through the training module's adapter (plain tensors)."""
    return fn(**loss_inputs(pred, batch), progress=progress)


# ---------------------------------------------------------------- reference: one mode at a time


def ref_nll(p, y, m):
    """p [B, T, 5+], y [B, T, 2], m [B, T] float -> [B]; written from the docs/method.md §2 formula."""
    lsx = torch.clamp(p[..., 2], -1.609, 5.0)
    lsy = torch.clamp(p[..., 3], -1.609, 5.0)
    r = torch.clamp(p[..., 4], -0.5, 0.5)
    sx, sy = torch.exp(lsx), torch.exp(lsy)
    dx, dy = y[..., 0] - p[..., 0], y[..., 1] - p[..., 1]
    quad = dx**2 / sx**2 + dy**2 / sy**2 - 2 * r * dx * dy / (sx * sy)
    val = lsx + lsy + 0.5 * torch.log(1 - r**2) + quad / (2 * (1 - r**2))
    return (val * m).sum(-1)


def ref_loss(pred, batch, method, sched, *, use_last=True, rw=1.0, vw=0.5, cw=1.0, cls_sum=False, eps=0.05):
    y, m = batch.target, batch.target_mask.float()
    valid = (m.sum(-1) > 0).float()
    nv = valid.sum().clamp(min=1)
    layers = pred.layer_trajs or [pred.trajs]
    logits_l = pred.layer_logits or [pred.logits]
    K = layers[-1].shape[1]

    def weights(tr):
        cols = []
        for k in range(K):
            e = torch.sqrt((tr[:, k, :, 0].detach() - y[..., 0]) ** 2 + (tr[:, k, :, 1].detach() - y[..., 1]) ** 2)
            cols.append((e * m).sum(-1) / m.sum(-1).clamp(min=1))
        d = torch.stack(cols, 1)
        if method == "awta":  # written out, not through the method's weights
            w = torch.exp(-(d - d.min(-1, keepdim=True).values) / sched["temperature"])
            q = w / w.sum(-1, keepdim=True)
        else:
            weighting = RelaxedWTA(eps) if method == "rwta" else METHOD[method]()
            q = weighting.weights(d, sched)
        return q, d.argmin(-1)

    total = 0.0
    q, win = weights(layers[-1])
    for tr, lg in zip(layers, logits_l):
        if not use_last:
            q, win = weights(tr)
        reg = 0.0
        vel = 0.0
        for k in range(K):
            reg = reg + q[:, k] * ref_nll(tr[:, k], y[..., :2], m)
            if tr.shape[-1] == 7:
                vel = vel + q[:, k] * ((tr[:, k, :, 5:7] - y[..., 2:4]).abs().sum(-1) * m).sum(-1)
        ce = -torch.log_softmax(lg, -1)[torch.arange(len(win)), win]
        cls = (ce * valid).sum() / (1.0 if cls_sum else nv)
        total = total + ((rw * reg + vw * vel) * valid).sum() / nv + cw * cls
    return total / len(layers)


def make_pred(B, K, T=60, C=5, layers=0, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)

    def one():
        t = torch.randn(B, K, T, C, generator=g, dtype=dtype)
        t[..., :2] = t[..., :2] * 5 + torch.cumsum(torch.randn(B, K, T, 2, generator=g, dtype=dtype), 2)
        t[..., 2:4] = t[..., 2:4] * 2.0  # some log sigmas beyond the clip range
        return t.requires_grad_(), torch.randn(B, K, generator=g, dtype=dtype).requires_grad_()

    if layers:
        tl = [one() for _ in range(layers)]
        return Prediction(trajs=tl[-1][0], logits=tl[-1][1], layer_trajs=[a for a, _ in tl],
                          layer_logits=[b for _, b in tl])
    t, lg = one()
    return Prediction(trajs=t, logits=lg)


def leaves(pred):
    return (pred.layer_trajs or [pred.trajs]) + (pred.layer_logits or [pred.logits])


def grads(loss, pred):
    return torch.autograd.grad(loss, leaves(pred))


def assert_rel(a, b, tol=1e-6):
    scale = b.abs().max().clamp(min=1e-30)
    assert ((a - b).abs().max() / scale).item() <= tol, ((a - b).abs().max() / scale).item()


def check_against_loop(pred, batch, loss_fn, method, **ref_kw):
    loss, parts = loss_of(loss_fn, pred, batch, PROG)
    ref = ref_loss(pred, batch, method, loss_fn.weighting.schedule_values(PROG, pred.num_modes), **ref_kw)
    assert torch.isfinite(loss)
    assert_rel(loss.detach(), ref.detach())
    for g, gr in zip(grads(loss, pred), grads(ref, pred)):
        assert_rel(g, gr)
    return loss, parts


# ---------------------------------------------------------------- equivalence with the loop


@pytest.mark.parametrize("K", [6, 64])
def test_awta_equals_per_mode_loop(K):
    batch = random_batch(batch_size=32, seed=1)
    batch.target_mask[3] = False  # one sample without a valid future, besides the random masked steps
    pred = make_pred(32, K, seed=K)
    fn = MultiHypothesisLoss(AnnealedWTA(T0=10.0, rho=0.834))
    assert 0 < fn.weighting.schedule_values(PROG, K)["temperature"] < 10
    check_against_loop(pred, batch, fn, "awta")


@pytest.mark.parametrize("method", ["wta", "rwta", "ewta", "dac"])
def test_other_methods_equal_per_mode_loop(method):
    batch = random_batch(batch_size=16, seed=2)
    pred = make_pred(16, 6, seed=3)
    weighting = METHOD[method](stage_epochs=2) if method in ("ewta", "dac") else METHOD[method]()
    fn = MultiHypothesisLoss(weighting)  # epoch 4: EWTA n = 1, DAC depth 2
    check_against_loop(pred, batch, fn, method)


@pytest.mark.parametrize("use_last", [True, False])
def test_multilayer_mtr_style_equals_loop(use_last):
    batch = random_batch(batch_size=8, seed=4)
    batch.target_mask[1, 30:] = False
    pred = make_pred(8, 6, C=7, layers=3, seed=5)
    fn = MultiHypothesisLoss(AnnealedWTA(T0=10.0), use_last=use_last, cls_reduction="sum", dense_weight=0.0)
    _, parts = check_against_loop(pred, batch, fn, "awta", use_last=use_last, cls_sum=True)
    assert "vel" in parts


def test_use_last_matters():
    batch = random_batch(batch_size=8, seed=4)
    pred = make_pred(8, 6, C=7, layers=3, seed=5)
    a, _ = loss_of(MultiHypothesisLoss(AnnealedWTA(), use_last=True), pred, batch, PROG)
    b, _ = loss_of(MultiHypothesisLoss(AnnealedWTA(), use_last=False), pred, batch, PROG)
    assert not torch.isclose(a, b)


def test_parts_add_up_to_loss():
    batch = random_batch(batch_size=8, seed=6)
    pred = make_pred(8, 6, C=7, layers=2, seed=7)
    pred.dense_future = torch.randn(8, 8, 60, 7)
    fn = MultiHypothesisLoss(AnnealedWTA(), reg_weight=0.7, vel_weight=0.3, cls_weight=2.0, dense_weight=0.5)
    loss, p = loss_of(fn, pred, batch, PROG)
    combo = 0.7 * p["reg"] + 0.3 * p["vel"] + 2.0 * p["cls"] + 0.5 * p["dense"]
    torch.testing.assert_close(loss.detach(), combo)
    assert p["loss"] == loss.detach()
    assert p["schedule"] == {"temperature": pytest.approx(10 * 0.834**4)}
    assert p["winner_hist"].shape == (6,) and int(p["winner_hist"].sum()) == 8
    assert 1.0 <= float(p["effective_hypotheses"]) <= 6.0


def test_velocity_only_with_seven_channels():
    batch = random_batch(batch_size=4, seed=8)
    _, p5 = loss_of(MultiHypothesisLoss(AnnealedWTA()), make_pred(4, 6, C=5), batch, PROG)
    _, p7 = loss_of(MultiHypothesisLoss(AnnealedWTA(), vel_weight=0.0), make_pred(4, 6, C=7), batch, PROG)
    assert "vel" not in p5 and "vel" not in p7 and "dense" not in p5


def test_cls_reduction_sum_is_batch_times_mean():
    batch = random_batch(batch_size=8, seed=9)
    pred = make_pred(8, 6)
    _, pm = loss_of(MultiHypothesisLoss(AnnealedWTA(), cls_reduction="mean"), pred, batch, PROG)
    _, ps = loss_of(MultiHypothesisLoss(AnnealedWTA(), cls_reduction="sum"), pred, batch, PROG)
    torch.testing.assert_close(ps["cls"], 8 * pm["cls"])


# ---------------------------------------------------------------- WTA properties


def test_wta_non_winners_get_zero_gradient():
    batch = random_batch(batch_size=16, seed=10)
    pred = make_pred(16, 6, seed=11)
    loss, _ = loss_of(MultiHypothesisLoss(WTA()), pred, batch, None)
    (g,) = torch.autograd.grad(loss, [pred.trajs])
    d = torch.linalg.vector_norm(pred.trajs[..., :2].detach() - batch.target[:, None, :, :2], dim=-1)
    m = batch.target_mask[:, None].float()
    winner = ((d * m).sum(-1) / m.sum(-1)).argmin(-1)
    is_win = torch.zeros(16, 6, dtype=torch.bool)
    is_win[torch.arange(16), winner] = True
    assert (g[~is_win] == 0).all()
    assert (g[is_win].abs().sum(dim=(-1, -2)) > 0).all()


def test_no_gradient_through_q():
    # with q not detached, the awta gradient would include d q / d mu; compare with q held constant
    batch = random_batch(batch_size=8, seed=12)
    pred = make_pred(8, 6, seed=13)
    fn = MultiHypothesisLoss(AnnealedWTA(T0=3.0), cls_weight=0.0, regression="l2")
    loss, _ = loss_of(fn, pred, batch, PROG)
    (g,) = torch.autograd.grad(loss, [pred.trajs])
    mu = pred.trajs[..., :2]
    err = torch.sqrt(((mu - batch.target[:, None, :, :2]) ** 2).sum(-1))
    m = batch.target_mask[:, None].float()
    ade = (err * m).sum(-1) / m.sum(-1)
    T = fn.weighting.schedule_values(PROG, 6)["temperature"]
    q = torch.softmax(-ade / T, -1)
    with_q_grad = ((q * (err * m).sum(-1)).sum(-1)).mean()
    detached = ((q.detach() * (err * m).sum(-1)).sum(-1)).mean()
    (g_free,) = torch.autograd.grad(with_q_grad, [pred.trajs], retain_graph=True)
    (g_det,) = torch.autograd.grad(detached, [pred.trajs])
    torch.testing.assert_close(g, g_det)
    assert not torch.allclose(g, g_free)


def test_awta_at_tiny_t_equals_wta_exactly():
    batch = random_batch(batch_size=16, seed=14)
    pred = make_pred(16, 6, C=7, layers=2, seed=15)
    late = Progress(epoch=500, step=0)  # T hits the 1e-8 floor
    a, pa = loss_of(MultiHypothesisLoss(AnnealedWTA()), pred, batch, late)
    w, pw = loss_of(MultiHypothesisLoss(WTA()), pred, batch, late)
    assert pa["schedule"]["temperature"] == 1e-8
    assert torch.equal(a, w)
    for ga, gw in zip(grads(a, pred), grads(w, pred)):
        assert torch.equal(ga, gw)


# ---------------------------------------------------------------- assignment variants


def test_fde_uses_last_valid_step():
    B, T = 1, 10
    batch = random_batch(batch_size=B, future_len=T, seed=16)
    batch.target.zero_()
    batch.target_mask[:] = True
    batch.target_mask[0, 6:] = False  # last valid step 5 ...
    batch.target_mask[0, 3] = False   # ... and a gap before it
    batch.target_final_idx[:] = 5
    trajs = torch.zeros(B, 2, T, 5)
    trajs[0, 0, :, 0] = 1.0           # mode 0: 1 m off everywhere (ADE 1, FDE 1)
    trajs[0, 1, :5, 0] = 3.0          # mode 1: 3 m off except at the last valid step (ADE 2.4, FDE 0)
    trajs[0, 1, 6:, 0] = 100.0        # far off only where invalid
    pred = Prediction(trajs=trajs, logits=torch.zeros(B, 2))
    _, pa = loss_of(MultiHypothesisLoss(WTA(), assign="ade"), pred, batch)
    _, pf = loss_of(MultiHypothesisLoss(WTA(), assign="fde"), pred, batch)
    assert pa["winner_hist"].tolist() == [1, 0] and pf["winner_hist"].tolist() == [0, 1]


def test_anchor_assignment_vanilla_mtr():
    batch = random_batch(batch_size=3, future_len=10, seed=17)
    batch.target_mask[:] = True
    batch.target_final_idx[:] = 9
    batch.target[:, 9, :2] = torch.tensor([[10.0, 0.0], [0.0, 10.0], [-9.0, 1.0]])
    anchors = torch.tensor([[0.0, 9.0], [11.0, 0.0], [-10.0, 0.0], [50.0, 50.0]])  # [K, 2]
    logits = torch.zeros(3, 4, requires_grad=True)
    pred = Prediction(trajs=torch.randn(3, 4, 10, 5), logits=logits, anchors=anchors)
    loss, p = loss_of(MultiHypothesisLoss(WTA(), assign="anchor", reg_weight=0.0), pred, batch)
    assert p["winner_hist"].tolist() == [1, 1, 1, 0]
    (g,) = torch.autograd.grad(loss, [logits])
    # CE gradient is (softmax - onehot) / B: negative only on the positive index j* = [1, 0, 2]
    assert [int(i) for i in g.argmin(-1)] == [1, 0, 2]
    per_b = Prediction(trajs=pred.trajs, logits=logits, anchors=anchors.expand(3, 4, 2))  # [B, K, 2] too
    anchor = MultiHypothesisLoss(WTA(), assign="anchor")
    torch.testing.assert_close(loss_of(anchor, per_b, batch)[0], loss_of(anchor, pred, batch)[0])
    with pytest.raises(ValueError, match="anchors"):
        loss_of(anchor, make_pred(3, 4, T=10), batch)


def test_effective_hypotheses_hand_case():
    B, T = 4, 5
    batch = random_batch(batch_size=B, future_len=T, seed=18)
    batch.target.zero_()
    batch.target_mask[:] = True
    trajs = torch.ones(B, 3, T, 5) * 5
    trajs[:2, 0, :, :2] = 0.0  # samples 0, 1 won by mode 0, samples 2, 3 by mode 2
    trajs[2:, 2, :, :2] = 0.0
    _, p = loss_of(MultiHypothesisLoss(WTA()), Prediction(trajs=trajs, logits=torch.zeros(B, 3)), batch)
    assert p["winner_hist"].tolist() == [2, 0, 2]
    assert float(p["effective_hypotheses"]) == pytest.approx(2.0)


# ---------------------------------------------------------------- samples without a valid future


@pytest.mark.parametrize("assign", ["ade", "fde"])
@pytest.mark.parametrize("method", ["wta", "awta", "ewta"])
def test_all_invalid_sample_contributes_zero(method, assign):
    batch = random_batch(batch_size=6, seed=19)
    batch.target_mask[2] = False
    batch.target[2] = 0.0
    pred = make_pred(6, 6, C=7, layers=2, seed=20)
    fn = MultiHypothesisLoss(METHOD[method](), assign=assign)
    loss, _ = loss_of(fn, pred, batch, PROG)
    assert torch.isfinite(loss)
    gs = grads(loss, pred)
    assert all(torch.isfinite(g).all() and (g[2] == 0).all() for g in gs)
    # the same as the batch without that sample
    keep = [0, 1, 3, 4, 5]
    sub = random_batch(batch_size=6, seed=19)
    for name in ("target", "target_mask", "target_final_idx"):
        setattr(sub, name, getattr(batch, name)[keep])
    sub_pred = Prediction(trajs=pred.trajs[keep], logits=pred.logits[keep],
                          layer_trajs=[t[keep] for t in pred.layer_trajs],
                          layer_logits=[lg[keep] for lg in pred.layer_logits])
    torch.testing.assert_close(loss, loss_of(fn, sub_pred, sub, PROG)[0])


def test_fully_invalid_batch_gives_zero_finite_loss():
    batch = random_batch(batch_size=4, seed=21)
    batch.target_mask[:] = False
    batch.target.zero_()
    pred = make_pred(4, 6, seed=22)
    loss, p = loss_of(MultiHypothesisLoss(AnnealedWTA()), pred, batch, PROG)
    assert loss.item() == 0.0
    assert all((g == 0).all() for g in grads(loss, pred))
    assert int(p["winner_hist"].sum()) == 0 and float(p["effective_hypotheses"]) == 0.0


# ---------------------------------------------------------------- dense future (MTR)


def test_dense_future_term():
    B, N, T = 3, 5, 8
    batch = random_batch(batch_size=B, num_agents=N, future_len=T, seed=23)
    batch.agent_future_mask[0] = False  # a sample with no agent future: contributes 0 to the batch mean
    batch.agent_future_mask[1, 2] = False
    df = torch.randn(B, N, T, 7, requires_grad=True)
    pred = make_pred(B, 6, T=T, C=7)
    pred.dense_future = df
    _, with_dense = loss_of(MultiHypothesisLoss(AnnealedWTA()), pred, batch, PROG)
    expect = []
    for b in range(B):
        vals = []
        for n in range(N):
            m = batch.agent_future_mask[b, n].float()
            if m.sum() == 0:
                continue
            nll = ref_nll(df[b, n][None], batch.agent_future[b, n, :, :2][None], m[None])[0]
            vel = ((df[b, n, :, 5:7] - batch.agent_future[b, n, :, 2:4]).abs().sum(-1) * m).sum()
            vals.append(nll + vel)
        expect.append(sum(vals) / max(len(vals), 1) if vals else torch.tensor(0.0))
    expect = torch.stack([torch.as_tensor(e) for e in expect]).mean()
    torch.testing.assert_close(with_dense["dense"], expect.detach(), rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------- configuration


def test_schedule_needs_progress_and_stage_length():
    batch = random_batch(batch_size=2, seed=24)
    pred = make_pred(2, 6)
    with pytest.raises(ValueError, match="Progress"):
        loss_of(MultiHypothesisLoss(AnnealedWTA()), pred, batch)
    with pytest.raises(ValueError, match="max_epochs"):
        loss_of(MultiHypothesisLoss(EvolvingWTA()), pred, batch, Progress(0, 0))
    loss, p = loss_of(MultiHypothesisLoss(DivideAndConquerWTA()), pred, batch, Progress(epoch=10, step=0, max_epochs=20))
    assert p["schedule"]["depth"] == 2 and math.isfinite(loss.item())
    with pytest.raises(ValueError):
        AnnealedWTA(T0=0.0)
    with pytest.raises(ValueError):
        MultiHypothesisLoss(WTA(), assign="mid")
    bad = Prediction(trajs=pred.trajs, logits=pred.logits, layer_trajs=[pred.trajs] * 2, layer_logits=[pred.logits])
    with pytest.raises(ValueError, match="layers"):
        loss_of(MultiHypothesisLoss(WTA()), bad, batch)


def test_no_schedule_state_resume_is_exact():
    fn = MultiHypothesisLoss(AnnealedWTA(T0=10.0, rho=0.834))
    assert len(fn.state_dict()) == 0 and not list(fn.parameters())
    batch = random_batch(batch_size=2, seed=25)
    for e in range(5):  # "training" does not advance anything inside the loss
        loss_of(fn, make_pred(2, 6, seed=e), batch, Progress(epoch=e, step=10 * e))
    fresh = MultiHypothesisLoss(AnnealedWTA(T0=10.0, rho=0.834))
    p = Progress(epoch=3, step=30)
    assert fn.weighting.schedule_values(p, 6) == fresh.weighting.schedule_values(p, 6) == {"temperature": 10.0 * 0.834**3}
