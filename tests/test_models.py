"""Wayformer and MTR: shapes for every config, masking, order invariance, gradients, sizes, dtypes."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from tests.helpers.model_builders import DATA, TINY, build, intention_file
from unitraj_awta.data.batch import random_batch
from unitraj_awta.models import MTR, Prediction, Wayformer, WayformerPolyline
from unitraj_awta.models.intention_points import FROZEN_SIX_VEHICLE

T = DATA["future_len"]


@pytest.fixture(scope="module")
def points64(tmp_path_factory):
    return str(intention_file(tmp_path_factory.mktemp("ip") / "points64.npz"))


def make(name: str, points64: str, seed: int = 0, **overrides) -> torch.nn.Module:
    if name == "mtr_nms" and "intention_points" not in overrides:
        overrides["intention_points"] = points64
    return build(name, seed=seed, **overrides)


def outputs(pred: Prediction) -> dict[str, torch.Tensor]:
    """Every tensor a model returns, flat."""
    out = {"trajs": pred.trajs, "logits": pred.logits}
    for i, (t, s) in enumerate(zip(pred.layer_trajs or [], pred.layer_logits or [])):
        out[f"layer{i}_trajs"], out[f"layer{i}_logits"] = t, s
    if pred.dense_future is not None:
        out["dense_future"] = pred.dense_future
    return out


def check_shapes(model: torch.nn.Module, pred: Prediction, B: int, N: int) -> None:
    if isinstance(model, (Wayformer, WayformerPolyline)):
        assert pred.trajs.shape == (B, 6, T, 5) and pred.logits.shape == (B, 6)
        assert model.queries.shape[0] >= 6
    else:
        K = model.num_queries
        assert pred.trajs.shape == (B, K, T, 7) and pred.logits.shape == (B, K)
        assert len(pred.layer_trajs) == len(pred.layer_logits) == 6
        assert pred.layer_trajs[-1] is pred.trajs and pred.layer_logits[-1] is pred.logits
        assert all(t.shape == (B, K, T, 7) for t in pred.layer_trajs)
        assert pred.dense_future.shape == (B, N, T, 7)
        assert pred.anchors.shape == (B, K, 2)
    sel = model.select_modes(pred, 6)
    assert sel.trajs.shape[:2] == (B, 6) and sel.probs.shape == (B, 6)
    assert torch.allclose(sel.probs.sum(-1), torch.ones(B), atol=1e-5)
    for name, t in outputs(pred).items():
        assert torch.isfinite(t).all(), name


@pytest.mark.parametrize("name", TINY)
@pytest.mark.parametrize("sizes", [(3, 5, 7, 4), (2, 12, 40, 20)])
def test_tiny_shapes_and_varying_sizes(name, sizes, points64):
    B, N, M, P = sizes
    model = make(name, points64).eval()
    batch = random_batch(B, N, M, P, seed=1)
    with torch.no_grad():
        check_shapes(model, model(batch), B, N)


@pytest.mark.slow  # among the longest of the suite (--durations); CI runs it
@pytest.mark.parametrize("name,low,high", [("wayformer", 15.2e6, 16e6), ("mtr", 60e6, 65.2e6),
                                           ("mtr_nms", 60e6, 65.2e6)])
def test_paper_size_parameters_and_one_forward(name, low, high, points64):
    model = make(name, points64).eval()
    n = sum(p.numel() for p in model.parameters())
    assert 0.9 * high <= n <= 1.1 * low, f"{name}: {n / 1e6:.2f} M parameters"
    if name == "mtr_nms":
        assert model.num_queries == 64 and model.nms
    if name == "mtr":
        assert model.num_queries == 6 and not model.nms
        assert torch.equal(model.intention_points[1], torch.from_numpy(FROZEN_SIX_VEHICLE))
        assert "intention_points" not in dict(model.named_parameters())
    batch = random_batch(2, 6, 20, 10, seed=2)
    with torch.no_grad():
        check_shapes(model, model(batch), 2, 6)


def scramble_padding(batch, seed: int = 5):
    """Random garbage in every masked slot, plus extra fully padded agents, polylines and points."""
    g = torch.Generator().manual_seed(seed)
    B, N, Tp, Fa = batch.agent_feats.shape
    _, M, P, Fm = batch.map_feats.shape
    a_mask = torch.cat([batch.agent_mask, torch.zeros(B, 3, Tp, dtype=torch.bool)], dim=1)
    a_feats = torch.cat([batch.agent_feats, torch.zeros(B, 3, Tp, Fa)], dim=1)
    a_feats = torch.where(a_mask[..., None], a_feats, torch.randn(a_feats.shape, generator=g) * 50)
    m_mask = torch.zeros(B, M + 4, P + 2, dtype=torch.bool)
    m_mask[:, :M, :P] = batch.map_mask
    m_feats = torch.zeros(B, M + 4, P + 2, Fm)
    m_feats[:, :M, :P] = batch.map_feats
    m_feats = torch.where(m_mask[..., None], m_feats, torch.randn(m_feats.shape, generator=g) * 50)
    a_type = torch.cat([batch.agent_type, torch.randint(1, 4, (B, 3), generator=g)], dim=1)
    fut = torch.cat([batch.agent_future, torch.zeros(B, 3, *batch.agent_future.shape[2:])], dim=1)
    fut_mask = torch.cat([batch.agent_future_mask, torch.zeros(B, 3, batch.agent_future_mask.shape[2],
                                                               dtype=torch.bool)], dim=1)
    return replace(batch, agent_feats=a_feats, agent_mask=a_mask, agent_type=a_type, map_feats=m_feats,
                   map_mask=m_mask, agent_future=fut, agent_future_mask=fut_mask)


@pytest.mark.parametrize("name", TINY)
def test_masked_entries_do_not_change_outputs(name, points64):
    model = make(name, points64).eval()
    batch = random_batch(4, 9, 24, 8, seed=3)
    padded = scramble_padding(batch)
    assert not torch.equal(padded.agent_feats[:, :9], batch.agent_feats)  # garbage really went in
    with torch.no_grad():
        ref, out = outputs(model(batch)), outputs(model(padded))
    for key in ref:
        got = out[key][:, :9] if key == "dense_future" else out[key]
        torch.testing.assert_close(got, ref[key], atol=2e-5, rtol=1e-4, msg=key)
    if "dense_future" in out:
        assert (out["dense_future"][:, 9:] == 0).all()


@pytest.mark.parametrize("name", TINY)
def test_permuting_context_agents_and_polylines(name, points64):
    """Outputs do not depend on the order of the map's polylines and points, nor (except for the paper's
    Wayformer, whose learned per-slot agent embedding makes the slot order an input) of the context agents."""
    model = make(name, points64).eval()
    batch = random_batch(3, 10, 30, 6, seed=4)
    g = torch.Generator().manual_seed(0)
    agents = torch.cat([torch.zeros(1, dtype=torch.long), 1 + torch.randperm(9, generator=g)])
    if isinstance(model, Wayformer):
        with torch.no_grad():  # a trained slot embedding (it is zero at init)
            model.agent_embed.copy_(torch.randn(model.agent_embed.shape, generator=g))
        agents = torch.arange(10)
    lines, points = torch.randperm(30, generator=g), torch.randperm(6, generator=g)
    perm = replace(batch, agent_feats=batch.agent_feats[:, agents], agent_mask=batch.agent_mask[:, agents],
                   agent_type=batch.agent_type[:, agents],
                   map_feats=batch.map_feats[:, lines][:, :, points], map_mask=batch.map_mask[:, lines][:, :, points])
    with torch.no_grad():
        ref, out = outputs(model(batch)), outputs(model(perm))
    for key in ref:
        expect = ref[key][:, agents] if key == "dense_future" else ref[key]
        torch.testing.assert_close(out[key], expect, atol=2e-5, rtol=1e-4, msg=key)


# MTR's first decoder layer starts from an all-zero query content (as the original): the weights that
# multiply it get an exactly zero gradient (their biases do not).
ZERO_CONTENT_WEIGHTS = {f"decoder.agent_layers.0.{proj}.weight" for proj in ("sa_q_content", "sa_k_content", "sa_v")
                        } | {"decoder.map_query_content.0.weight"}


@pytest.mark.parametrize("name", TINY)
def test_gradients_reach_every_parameter(name, points64):
    model = make(name, points64, dropout=0.1).train()
    batch = random_batch(4, 9, 24, 8, seed=6)
    pred = model(batch)
    loss = sum(t.float().square().mean() for t in outputs(pred).values())
    loss.backward()
    for pname, p in model.named_parameters():
        assert p.grad is not None, pname
        assert torch.isfinite(p.grad).all(), pname
        if isinstance(model, MTR) and pname in ZERO_CONTENT_WEIGHTS:
            assert p.grad.abs().max() == 0, pname
        elif isinstance(model, Wayformer) and pname == "agent_embed":
            # one row per agent slot (the target's copy, then the agents): slots that no sample fills get none
            used = torch.cat([torch.ones(1, dtype=torch.bool), batch.agent_valid.any(0)])
            assert not used.all() and torch.equal(p.grad[:10].abs().amax(-1) > 0, used), pname
            assert (p.grad[10:] == 0).all(), pname
        else:
            assert p.grad.abs().max() > 0, pname


@pytest.mark.parametrize("name", TINY)
def test_nearly_empty_samples_give_finite_outputs_and_gradients(name, points64):
    model = make(name, points64).train()
    batch = random_batch(3, 6, 10, 5, seed=7)
    a_mask, m_mask = batch.agent_mask.clone(), batch.map_mask.clone()
    a_mask[0] = False
    a_mask[0, 0, -1] = True  # sample 0: one agent with one frame, one polyline with one point
    m_mask[0] = False
    m_mask[0, 0, 0] = True
    m_mask[1] = False  # sample 1: no map at all
    nearly_empty = replace(batch, agent_mask=a_mask, map_mask=m_mask,
                           agent_feats=batch.agent_feats * a_mask[..., None],
                           map_feats=batch.map_feats * m_mask[..., None])
    pred = model(nearly_empty)
    for key, t in outputs(pred).items():
        assert torch.isfinite(t).all(), key
    sum(t.square().mean() for t in outputs(pred).values()).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


@pytest.mark.parametrize("name", TINY)
def test_bf16_autocast_forward_and_backward(name, points64):
    model = make(name, points64).train()
    batch = random_batch(2, 6, 12, 5, seed=8)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        pred = model(batch)
        loss = sum(t.float().square().mean() for t in outputs(pred).values())
    assert pred.logits.dtype == torch.bfloat16  # autocast really ran the heads in bf16
    loss.backward()
    assert torch.isfinite(loss)
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


@pytest.mark.parametrize("name", TINY)
def test_dtype_follows_the_inputs(name, points64):
    model = make(name, points64).double().eval()
    batch = random_batch(2, 5, 8, 4, seed=9)
    batch = replace(batch, agent_feats=batch.agent_feats.double(), map_feats=batch.map_feats.double())
    with torch.no_grad():
        pred = model(batch)
    assert all(t.dtype == torch.float64 for t in outputs(pred).values())


@pytest.mark.parametrize("name", TINY)
def test_same_seed_same_model(name, points64):
    a, b = make(name, points64, seed=3).eval(), make(name, points64, seed=3).eval()
    c = make(name, points64, seed=4)
    for (na, pa), pb in zip(a.named_parameters(), b.parameters()):
        assert torch.equal(pa, pb), na
    assert any(not torch.equal(pa, pc) for pa, pc in zip(a.parameters(), c.parameters()))
    batch = random_batch(2, 5, 8, 4, seed=10)
    with torch.no_grad():
        assert torch.equal(a(batch).trajs, b(batch).trajs)


def test_feature_dimensions_come_from_the_data_config():
    data = {"agent_feat_dim": 29, "map_feat_dim": 25, "future_len": 30, "past_len": 11}
    batch = random_batch(2, 5, 8, 4, past_len=11, future_len=30, map_feat_dim=25, seed=11)
    for name in TINY:
        model = build(name, data=data).eval()
        with torch.no_grad():
            pred = model(batch)
        assert pred.trajs.shape[2] == 30
    with pytest.raises(ValueError, match="agent_feat_dim"):
        build("wayformer_tiny")(batch)


def test_wayformer_decodes_the_first_six_of_64_queries():
    model = build("wayformer").eval()
    assert model.queries.shape == (64, 256)
    assert model.queries.std().item() == pytest.approx(0.1, rel=0.1)  # init scale 0.1
    tiny = build("wayformer_tiny").eval()
    batch = random_batch(2, 5, 8, 4, seed=12)
    with torch.no_grad():
        tiny.queries[1] = tiny.queries[0]  # equal queries -> equal modes: mode k is query k
        same = tiny(batch)
        tiny.queries[8] += 1.0  # query 8 (of 16) is not decoded, yet shapes the others
        other = tiny(batch)
    torch.testing.assert_close(same.trajs[:, 0], same.trajs[:, 1])
    assert not torch.allclose(same.trajs[:, 2], same.trajs[:, 3])
    assert not torch.allclose(same.trajs, other.trajs) and other.trajs.shape[1] == 6
