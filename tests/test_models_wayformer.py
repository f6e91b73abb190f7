"""The paper's Wayformer (`model=wayformer`) against the official code (MF_aWTA / UniTraj `models/wayformer/`).

Reference figures were measured by running the official module itself (valeoai/MF_aWTA at 8be4afd,
`unitraj/models/wayformer/`, with its `method/wayformer.yaml` plus past_len 21 / future_len 60, its base
class stubbed, torch 2.13 CPU) in a scratch folder outside the repository, on the very inputs built here,
on 2026-12-14. At one torch seed the official module and ours hold the same weights (same creation order)
and give the same outputs: max |difference| <= 3.1e-6 on the AV2 and all 14 nuScenes-mini samples, seeds 0-4.
The official spread there is 0.51-0.74 m (seeds 0-4). Issue 12 quotes 0.45-0.51 m on inputs it does not
name; counting all K^2 pairs (i = j included) would scale the figures here by 5/6.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from benchmarks.bench_models import mode_spread, real_samples
from tests.helpers.model_builders import build
from tests.helpers.real_data_copies import DATA
from tests.helpers.real_data_copies import REPO as ROOT
from unitraj_awta.data.batch import Batch, random_batch
from unitraj_awta.models import Wayformer, WayformerPolyline
from unitraj_awta.optim import network_config

OFFICIAL_PARAMETERS = 15_184_685  # UniTraj's method/wayformer.yaml: 39 / 29 features, 32 agents, T = 60

# Official network, torch.manual_seed(0), eval, on `fixed_input()` with the embeddings of `set_embeddings`:
OFFICIAL_SUM, OFFICIAL_SUM_SQ = 73.447372, 1945.854475
OFFICIAL_ENDPOINTS = [
    -0.007247, 0.336445, -0.532197, 0.152905, -0.110915, -0.164883,
    -0.407762, -0.065595, -0.392636, -0.708092, 0.037363, -0.632640,
    0.653834, 1.508219, -0.096193, 1.221508, 1.171089, 1.094331,
    0.389159, 0.978611, 0.165922, 0.271431, 0.742570, 0.442557]  # trajs[:, :, -1, :2], [2, 6, 2] flattened
OFFICIAL_LOGITS = [
    0.334714, 1.010553, 1.227022, -0.532168, 1.039237, -0.118124,
    -0.772315, -0.107386, 0.369900, -1.059467, 0.281810, -1.071141]  # [2, 6]

# Mean pairwise endpoint distance of the 6 hypotheses at init (`mode_spread`), official network, eval mode,
# seeds 0 / 1 / 2, on the samples that `real_batches` builds (UniTraj window, Wayformer sizes 32 x 384 x 30)
# (the earlier network, `wayformer_polyline`, spreads 0.063-0.086 m there; `wayformer_tiny` 0.14-0.15 m).
OFFICIAL_SPREAD = {"av2": (0.5998, 0.5451, 0.6825), "nuscenes": (0.5636, 0.5778, 0.6209)}


def compose_model(name: str):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        return network_config(compose("train", [f"model={name}", "run_dir=/tmp/unused", "run_name=x"]).model)


def fixed_input() -> Batch:
    """A small input that depends on torch's generator only: 2 samples, 4 agents, 5 polylines x 6 points."""
    g = torch.Generator().manual_seed(0)
    B, N, M, P = 2, 4, 5, 6
    agent_mask = torch.rand(B, N, 21, generator=g) > 0.3
    agent_mask[:, 0, -1] = True
    agent_feats = torch.randn(B, N, 21, 39, generator=g) * agent_mask[..., None]
    map_mask = torch.rand(B, M, P, generator=g) > 0.3
    map_feats = torch.randn(B, M, P, 29, generator=g) * 5 * map_mask[..., None]
    return replace(random_batch(B, N, M, P, seed=0), agent_feats=agent_feats, agent_mask=agent_mask,
                   map_feats=map_feats, map_mask=map_mask)


def set_embeddings(slots: int, frames: int, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Non-zero agent [slots, dim] and temporal [frames, dim] embeddings (both are zero at init)."""
    agent = torch.linspace(-0.5, 0.5, slots * dim).view(slots, dim)
    time = torch.linspace(0.3, -0.3, frames * dim).view(frames, dim).flip(-1)
    return agent, time


@pytest.fixture(scope="module")
def real_batches(tmp_path_factory) -> dict[str, Batch]:
    """The AV2 scenario's 2 samples and every other one of the nuScenes-mini scenes' 14, through the pipeline."""
    return real_samples(DATA, "wayformer", tmp_path_factory.mktemp("caches"))


def test_paper_config_has_the_official_parameter_count():
    model = instantiate(compose_model("wayformer"))
    assert isinstance(model, Wayformer)
    assert sum(p.numel() for p in model.parameters()) == OFFICIAL_PARAMETERS
    assert model.queries.shape == (64, 256) and model.num_modes == 6
    assert model.agent_embed.shape == (33, 256) and model.time_embed.shape == (21, 256)
    assert len(model.encoder.layers) == 2 and len(model.decoder.cross_layers) == 8


def test_paper_config_gives_the_official_outputs_at_seed_0():
    torch.manual_seed(0)
    model = instantiate(compose_model("wayformer")).eval()
    agent, time = set_embeddings(33, 21, 256)
    with torch.no_grad():
        model.agent_embed.copy_(agent)
        model.time_embed.copy_(time)
        pred = model(fixed_input())
    assert pred.trajs.sum().item() == pytest.approx(OFFICIAL_SUM, rel=1e-5)
    assert pred.trajs.double().square().sum().item() == pytest.approx(OFFICIAL_SUM_SQ, rel=1e-5)
    torch.testing.assert_close(pred.trajs[:, :, -1, :2].flatten(), torch.tensor(OFFICIAL_ENDPOINTS),
                               atol=2e-5, rtol=1e-5)
    torch.testing.assert_close(pred.logits.flatten(), torch.tensor(OFFICIAL_LOGITS), atol=2e-5, rtol=1e-5)


def test_init_is_the_official_one():
    model = build("wayformer", seed=1)
    for lin in (model.map_in, model.agent_in, model.traj_head, model.score_head):
        fan_in, fan_out = lin.weight.shape[1], lin.weight.shape[0]
        xavier_std = (2.0 * 2.0 / (fan_in + fan_out)) ** 0.5  # gain sqrt 2
        assert lin.weight.std().item() == pytest.approx(xavier_std, rel=0.15)
        assert (lin.bias == 0).all()
    for part in (model.encoder, model.decoder):
        linears = [m for m in part.modules() if isinstance(m, torch.nn.Linear)]
        assert linears
        for lin in linears:
            assert lin.weight.std().item() == pytest.approx(0.02, rel=0.1) and (lin.bias == 0).all()
    assert model.encoder.latents.std().item() == pytest.approx(0.02, rel=0.1)
    assert model.queries.std().item() == pytest.approx(0.1, rel=0.1)
    assert (model.agent_embed == 0).all() and (model.time_embed == 0).all()


def test_initial_spread_is_the_official_networks(real_batches):
    """The hypotheses at init must spread like the official network's (within 2x; it is what decides when
    aWTA's hypotheses separate). Official figures: `OFFICIAL_SPREAD` (module docstring for the source).
    The earlier network (`wayformer_polyline`: PyTorch's default init, MLP head) fails it at 0.06-0.09 m."""
    cfg = compose_model("wayformer")
    for name, batch in real_batches.items():
        ours = []
        for seed in range(3):
            torch.manual_seed(seed)
            with torch.no_grad():
                ours.append(mode_spread(instantiate(cfg).eval()(batch).trajs))
        official = sum(OFFICIAL_SPREAD[name]) / 3
        mean = sum(ours) / 3
        assert official / 2 <= mean <= 2 * official, f"{name}: spread {ours} m, official {OFFICIAL_SPREAD[name]} m"


def test_map_points_are_tokens_and_padding_is_free():
    """Every valid map point is one token (its own Linear + SELU), and padded points are not attended."""
    model = build("wayformer_tiny").eval()
    batch = fixed_input()
    tokens, valid = model.tokens(batch)
    n_agent_tokens = (batch.agent_feats.shape[1] + 1) * 21
    assert tokens.shape[1] == n_agent_tokens + int(batch.map_mask.sum((1, 2)).max())
    assert valid[:, n_agent_tokens:].sum().item() == batch.map_mask.sum().item()
    # the copy of the predicted agent counts every frame as valid (the official ego slot)
    assert valid[:, :21].all()
    # moving one valid point moves the output; it is not pooled away with its polyline's others
    m, p = batch.map_mask[0].nonzero()[0].tolist()
    feats = batch.map_feats.clone()
    feats[0, m, p, 0] += 3.0
    with torch.no_grad():
        ref, moved = model(batch), model(replace(batch, map_feats=feats))
    assert not torch.allclose(ref.trajs[0], moved.trajs[0])
    torch.testing.assert_close(ref.trajs[1], moved.trajs[1])


def test_agent_slots_follow_the_official_layout():
    """Slot 0 is a copy of agent 0, slot i + 1 agent i; the slot embedding makes agent order matter."""
    model = build("wayformer_tiny").eval()
    batch = fixed_input()
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        model.agent_embed.copy_(torch.randn(model.agent_embed.shape, generator=g))
        ref = model(batch)
        order = torch.tensor([0, 2, 1, 3])
        swapped = model(replace(batch, agent_feats=batch.agent_feats[:, order],
                                agent_mask=batch.agent_mask[:, order]))
    assert not torch.allclose(ref.trajs, swapped.trajs, atol=1e-4)
    too_many = random_batch(1, model.max_agents + 1, 4, 3, seed=1)
    with pytest.raises(ValueError, match="max_agents"):
        model(too_many)


def test_polyline_variant_is_the_earlier_network():
    model = instantiate(compose_model("wayformer_polyline"))
    assert isinstance(model, WayformerPolyline)
    assert sum(p.numel() for p in model.parameters()) == 15_155_437
    tiny = build("wayformer_polyline_tiny")
    assert isinstance(tiny, WayformerPolyline) and tiny.queries.shape == (16, 64)


@pytest.mark.parametrize("name", ["wayformer", "wayformer_tiny", "wayformer_polyline", "wayformer_polyline_tiny"])
def test_optim_config_follows_the_model_name(name):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", [f"model={name}", "run_dir=/tmp/unused", "run_name=x"])
    assert cfg.model.scheduler._target_.endswith("OneCycleLR")
    assert cfg.model.scheduler.max_lr == (5.0e-3 if name.endswith("tiny") else 2.0e-4)
