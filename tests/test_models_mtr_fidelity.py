"""`model=mtr` against MF_aWTA's MTR_wo_anchor (@8be4afd, the network behind the paper's MTR numbers):
parameter count and per-module sizes, the decoder layer's query/key positions, the official init and
dropout, the sine embedding, and the intention-point query path.

The official figures below were read off MF_aWTA's `MotionTransformer` built from its
`mtr_av2_awta.yaml` + `method/MTR_wo_anchor.yaml` on CPU (its CUDA ops stubbed; they hold no parameters).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from tests.helpers.model_builders import build
from unitraj_awta.data.batch import random_batch
from unitraj_awta.models.layers import sine_embedding
from unitraj_awta.optim import network_config

CONF = Path(__file__).resolve().parents[1] / "conf"

OFFICIAL_TOTAL = 65_241_474
# our module -> (the official module(s), their parameter count)
OFFICIAL_MODULES = {
    "encoder.agent_encoder": ("context_encoder.agent_polyline_encoder", 339_968),
    "encoder.map_encoder": ("context_encoder.map_polyline_encoder", 43_776),
    "encoder.layers": ("context_encoder.self_attn_layers", 4_738_560),
    "decoder.in_proj_center": ("motion_decoder.in_proj_center_obj", 394_240),
    "decoder.in_proj_agent": ("motion_decoder.in_proj_obj", 394_240),
    "decoder.in_proj_map": ("motion_decoder.in_proj_map", 131_584),
    "decoder.agent_layers": ("motion_decoder.obj_decoder_layers", 33_103_872),
    "decoder.map_layers": ("motion_decoder.map_decoder_layers", 8_294_400),
    "decoder.map_query_content": ("motion_decoder.map_query_content_mlps", 787_968),
    "decoder.map_query_pos": ("motion_decoder.map_query_embed_mlps", 131_328),
    "decoder.dense.pos_mlp": ("motion_decoder.obj_pos_encoding_layer", 526_848),
    "decoder.dense.head": ("motion_decoder.dense_future_head", 1_003_940),
    "decoder.dense.future_mlp": ("motion_decoder.future_traj_mlps", 648_704),
    "decoder.dense.fusion": ("motion_decoder.traj_fusion_mlps", 1_050_112),
    "decoder.query_mlp": ("motion_decoder.intention_query_mlps", 525_824),
    "decoder.fusion": ("motion_decoder.query_feature_fusion_layers", 5_514_240),
    "decoder.reg_heads": ("motion_decoder.motion_reg_heads", 4_450_776),
    "decoder.cls_heads": ("motion_decoder.motion_cls_heads", 3_161_094),
}


@pytest.fixture(scope="module")
def paper_mtr():
    with initialize_config_dir(str(CONF), version_base="1.3"):
        cfg = compose("train", ["model=mtr"])
    torch.manual_seed(0)
    return cfg, instantiate(network_config(cfg.model))


def count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_parameter_count_equals_mtr_wo_anchor_module_by_module(paper_mtr):
    cfg, model = paper_mtr
    assert count(model) == OFFICIAL_TOTAL
    modules = dict(model.named_modules())
    for ours, (official, n) in OFFICIAL_MODULES.items():
        assert count(modules[ours]) == n, f"{ours} (official {official})"
    assert sum(n for _, n in OFFICIAL_MODULES.values()) == OFFICIAL_TOTAL  # the table covers everything
    # MF_aWTA's configs (both MTR and MTR_wo_anchor): 7 neighbours in the encoder's local attention
    assert cfg.model.encoder_knn == 7 and model.num_queries == 6


def test_every_decoder_layer_adds_the_query_and_key_positions(paper_mtr):
    """MTR builds its decoder layers with keep_query_pos=True: every layer's cross-attention adds the
    projected query position to the query and the key position to the key, not only the first."""
    _, model = paper_mtr
    for layers, d in ((model.decoder.agent_layers, 512), (model.decoder.map_layers, 256)):
        assert len(layers) == 6
        for layer in layers:
            assert layer.ca_q_pos.weight.shape == (d, d)
    # behaviour: a later (tiny) layer's output depends on the query position through its cross-attention
    tiny = build("mtr_tiny").decoder.agent_layers[3].eval()
    x, pos, sine = torch.randn(2, 6, 48), torch.randn(2, 6, 48), torch.randn(2, 6, 48)
    mem, mem_pos = torch.randn(2, 9, 48), torch.randn(2, 9, 48)
    mask = torch.ones(2, 1, 9, dtype=torch.bool)
    with torch.no_grad():
        ref = tiny(x, pos, sine, mem, mem_pos, mask)
        tiny.ca_q_pos.weight.zero_()
        tiny.ca_q_pos.bias.zero_()
        assert not torch.allclose(tiny(x, pos, sine, mem, mem_pos, mask), ref)


def test_init_and_dropout_as_mtr(paper_mtr):
    _, model = paper_mtr
    d = 256
    bound = math.sqrt(6.0 / (d + 3 * d))  # xavier-uniform over the stacked [3d, d] in-projection
    for layer in model.encoder.layers:
        for proj in (layer.attn.q_proj, layer.attn.k_proj, layer.attn.v_proj):
            w = proj.weight.detach()
            assert w.abs().max() <= bound and float(w.std()) == pytest.approx(bound / math.sqrt(3), rel=0.02)
            assert (proj.bias == 0).all()
        assert (layer.attn.out_proj.bias == 0).all() and layer.attn.dropout == 0.1
        assert any(isinstance(m, torch.nn.Dropout) and m.p == 0.1 for m in layer.ff)
    for layer in [*model.decoder.agent_layers, *model.decoder.map_layers]:
        assert (layer.sa_out.bias == 0).all() and (layer.ca_out.bias == 0).all()
        assert (layer.ca_q_content.bias != 0).any()  # the other projections keep PyTorch's default init
        assert layer.dropout == 0.1 and any(isinstance(m, torch.nn.Dropout) for m in layer.ff)


def test_sine_embedding_is_dab_detrs():
    """gen_sineembed_for_position: [y-block, x-block], each sin(a_0), cos(a_0), sin(a_1), ... with
    a_j = 2 pi p / 10000^(2 j / (dim / 2))."""
    pos = torch.tensor([[0.0, 0.0], [139.33, 0.24], [-33.7, 17.9], [194.08, -1.16]])
    for dim in (48, 256, 512):
        half = dim // 2
        expect = torch.zeros(len(pos), dim, dtype=torch.float64)
        for block, coord in enumerate((1, 0)):  # y, then x
            for j in range(half // 2):
                a = pos[:, coord].double() * 2 * math.pi / 10000 ** (2 * j / half)
                expect[:, block * half + 2 * j] = a.sin()
                expect[:, block * half + 2 * j + 1] = a.cos()
        # float32 angles of up to ~1200 rad: ~1e-4 absolute rounding; a wrong channel order is off by O(1)
        torch.testing.assert_close(sine_embedding(pos, dim).double(), expect, rtol=0, atol=3e-4)


def _decode(model, batch, anchors):
    enc = model.encoder(batch)
    with torch.no_grad():
        return model.decoder(enc, anchors)["layer_trajs"]


@pytest.mark.slow  # among the longest of the suite (--durations); CI runs it
@pytest.mark.parametrize("train", [False, True])
def test_zero_content_queries_differ_only_by_their_centres(train):
    """MTR's queries start with zero content, so a query is its intention point: queries with the same
    centre predict the same, permuting the centres permutes the predictions (batch norm over the B * K
    query rows included), and distinct centres give distinct predictions. In float64: the batch norm
    divides by the small spread between near-identical queries, which magnifies float32 rounding."""
    torch.manual_seed(0)
    model = build("mtr_tiny").double().train(train)
    batch = random_batch(3, 5, 12, 6, seed=4)
    batch = replace(batch, agent_feats=batch.agent_feats.double(), map_feats=batch.map_feats.double())
    centres = model.anchors(batch.object_type).double()
    centres[:, 4] = centres[:, 1]  # queries 1 and 4 share a centre
    perm = torch.tensor([5, 3, 0, 4, 2, 1])
    with torch.no_grad():
        out = _decode(model, batch, centres)
        permuted = _decode(model, batch, centres[:, perm])
    for layer, layer_p in zip(out, permuted):
        torch.testing.assert_close(layer[:, 1], layer[:, 4], rtol=0, atol=1e-9)
        torch.testing.assert_close(layer[:, perm], layer_p, rtol=1e-9, atol=1e-9)
        ends = layer[:, [0, 1, 2, 3, 5], -1, :2]
        gaps = torch.cdist(ends, ends) + torch.eye(5) * 1e9
        assert gaps.min() > 1e-6  # distinct centres, distinct endpoints

    # learned per-query content breaks it: same centre, different predictions
    torch.manual_seed(0)
    rand = build("mtr_tiny", query_init="random").double().train(train)
    with torch.no_grad():
        last = _decode(rand, batch, centres)[-1]
    assert (last[:, 1] - last[:, 4]).abs().max() > 1e-3
