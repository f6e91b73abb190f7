"""Model building blocks: k-NN local attention, masked attention, pooling, NMS, mode selection."""

from __future__ import annotations

import pytest
import torch

from unitraj_awta.models.layers import (
    PolylineEncoder,
    RowBatchNorm,
    attend,
    attention_mask,
    mlp,
    sine_embedding,
)
from unitraj_awta.models.local_attention import (
    _gathered,
    gathered_attention,
    knn_neighbors,
    local_attention,
    neighbor_mask,
    unique_neighbors,
)
from unitraj_awta.models.mtr_decoder import nearest_to_waypoints
from unitraj_awta.models.nms import batch_nms
from unitraj_awta.models.prediction import Prediction
from unitraj_awta.models.selection import select_nms, select_top


def test_knn_neighbors_match_brute_force():
    g = torch.Generator().manual_seed(0)
    pos = torch.randn(3, 20, 2, generator=g) * 10
    valid = torch.rand(3, 20, generator=g) > 0.3
    valid[2] = False
    valid[2, :3] = True  # fewer valid tokens than k
    idx, ok = knn_neighbors(pos, valid, 5)
    for b in range(3):
        for i in range(20):
            if not valid[b, i]:
                assert not ok[b, i].any()
                continue
            cand = [j for j in range(20) if valid[b, j]]
            d = {j: (pos[b, i] - pos[b, j]).norm().item() for j in cand}
            expect = sorted(cand, key=d.get)[:5]
            assert idx[b, i][ok[b, i]].tolist() == expect


def dense_reference(q, k, v, idx, ok):
    """Per-query softmax over exactly its own valid neighbours, in float64 loops."""
    B, H, Q, _ = q.shape
    out = torch.zeros(B, H, Q, v.shape[-1], dtype=torch.float64)
    for b in range(B):
        for i in range(Q):
            nb = sorted(set(idx[b, i][ok[b, i]].tolist()))
            if not nb:
                continue
            for h in range(H):
                logits = k[b, h, nb].double() @ q[b, h, i].double() / q.shape[-1] ** 0.5
                out[b, h, i] = torch.softmax(logits, 0) @ v[b, h, nb].double()
    return out


def test_local_attention_equals_dense_reference_on_the_same_neighbours():
    g = torch.Generator().manual_seed(1)
    B, H, N, E = 2, 3, 16, 8
    pos = torch.randn(B, N, 2, generator=g) * 5
    valid = torch.rand(B, N, generator=g) > 0.25
    q, k = torch.randn(B, H, N, E, generator=g), torch.randn(B, H, N, E, generator=g)
    v = torch.randn(B, H, N, 4, generator=g)  # value width may differ from the key width
    idx, ok = knn_neighbors(pos, valid, 4)
    got = local_attention(q, k, v, idx, ok)
    torch.testing.assert_close(got.double(), dense_reference(q, k, v, idx, ok), atol=1e-5, rtol=1e-5)
    # and with duplicated / invalid entries in hand-made lists
    idx2 = torch.randint(0, N, (B, N, 6), generator=g)
    ok2 = torch.rand(B, N, 6, generator=g) > 0.3
    ok2[0, 0] = False
    got2 = local_attention(q, k, v, idx2, ok2)
    torch.testing.assert_close(got2.double(), dense_reference(q, k, v, idx2, ok2), atol=1e-5, rtol=1e-5)
    assert (got2[0, :, 0] == 0).all()


def test_neighbor_mask_ignores_invalid_duplicates():
    idx = torch.tensor([[[2, 2, 0, 1]]])
    ok = torch.tensor([[[False, True, False, True]]])
    assert neighbor_mask(idx, ok, 4).tolist() == [[[False, True, True, False]]]


def test_attend_without_keys_is_zero_and_differentiable():
    g = torch.Generator().manual_seed(2)
    q = torch.randn(2, 2, 3, 4, generator=g, requires_grad=True)
    k, v = torch.randn(2, 2, 5, 4, generator=g), torch.randn(2, 2, 5, 4, generator=g)
    mask = torch.rand(2, 3, 5, generator=g) > 0.5
    mask[1] = False
    mask[0, 0] = True
    out = attend(q, k, v, mask)
    assert (out[1] == 0).all() and torch.isfinite(out).all()
    out.sum().backward()
    assert torch.isfinite(q.grad).all()
    torch.testing.assert_close(attend(q, k, v, attention_mask(mask)), out)
    ref = torch.softmax(q[0, :, 0:1] @ k[0].transpose(-1, -2) / 2.0, -1) @ v[0]  # row 0 sees every key
    torch.testing.assert_close(out[0, :, 0:1], ref)


def test_sine_embedding_is_distinct_and_bounded():
    pos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [150.0, -20.0]])
    emb = sine_embedding(pos, 16)
    assert emb.shape == (4, 16) and emb.abs().max() <= 1
    assert torch.cdist(emb, emb).fill_diagonal_(1).min() > 0.1
    with pytest.raises(ValueError):
        sine_embedding(pos, 18)


def test_polyline_encoder_pools_only_valid_points():
    torch.manual_seed(0)
    enc = PolylineEncoder(5, 8, 3, 1, 6)
    x = torch.randn(2, 3, 4, 5)
    mask = torch.ones(2, 3, 4, dtype=torch.bool)
    mask[0, 1, 2:] = False
    mask[1, 2] = False
    out = enc(x, mask)
    alone = enc(x[0:1, 1:2, :2], mask[0:1, 1:2, :2])  # the same polyline without its padding
    torch.testing.assert_close(out[0, 1], alone[0, 0])
    assert (out[1, 2] == 0).all() and (out[0, 0] != 0).any()


def test_layer_norm_mlp_keeps_its_bias_and_sees_the_scale_of_its_input():
    """A bias-free Linear before LayerNorm is blind to scale (LN(W a x) = LN(W x)): a PointNet on raw
    metres could not tell 10 m/s from 20 m/s. Before a BatchNorm the bias is redundant and dropped."""
    torch.manual_seed(0)
    layer = mlp([3, 16, 2])
    assert layer[0].bias is not None and isinstance(layer[1], torch.nn.LayerNorm)
    x = torch.randn(5, 3) * 10
    assert not torch.allclose(layer(x), layer(2 * x))
    batch = mlp([3, 16, 2], norm="batch")
    assert batch[0].bias is None and isinstance(batch[1], RowBatchNorm)
    assert len(mlp([3, 16, 2], norm=False)) == 3  # Linear, ReLU, Linear
    with pytest.raises(ValueError, match="norm"):
        mlp([3, 4], norm="group")


def test_row_batch_norm_normalises_all_rows_and_keeps_running_stats_for_single_rows():
    torch.manual_seed(0)
    bn, ref = RowBatchNorm(4), torch.nn.BatchNorm1d(4)
    x = torch.randn(3, 5, 4) * 3 + 1
    torch.testing.assert_close(bn(x), ref(x.reshape(15, 4)).view(3, 5, 4))
    torch.testing.assert_close(bn.bn.running_mean, ref.running_mean)
    before = bn.bn.running_mean.clone()
    for rows in (0, 1):  # no batch statistics: running ones, untouched (BatchNorm1d raises / writes NaN)
        out = bn(torch.randn(rows, 4))
        assert out.shape == (rows, 4) and torch.isfinite(out).all()
    torch.testing.assert_close(bn.bn.running_mean, before)
    sync = torch.nn.SyncBatchNorm.convert_sync_batchnorm(torch.nn.Sequential(bn))
    assert isinstance(sync[0], RowBatchNorm) and isinstance(sync[0].bn, torch.nn.SyncBatchNorm)
    bn.eval()
    one = torch.randn(1, 4)
    bn.train()
    torch.testing.assert_close(bn(one), bn.eval()(one))


def test_batch_norm_polyline_encoder_ignores_padded_points_in_training():
    torch.manual_seed(0)
    enc = PolylineEncoder(5, 8, 3, 1, 6, norm="batch").train()
    x = torch.randn(2, 3, 4, 5)
    mask = torch.ones(2, 3, 4, dtype=torch.bool)
    mask[0, 1, 2:] = False
    junk = x.clone()
    junk[~mask] = 1e4
    torch.testing.assert_close(enc(x, mask), enc(junk, mask))


def test_nearest_to_waypoints_matches_brute_force():
    g = torch.Generator().manual_seed(3)
    map_pos = torch.randn(2, 30, 2, generator=g) * 20
    valid = torch.rand(2, 30, generator=g) > 0.2
    way = torch.randn(2, 4, 7, 2, generator=g) * 20
    got = nearest_to_waypoints(map_pos, valid, way, 5, max_elems=50)  # forces chunking over waypoints
    for b in range(2):
        for q in range(4):
            d = torch.cdist(way[b, q], map_pos[b]).amin(0).masked_fill(~valid[b], float("inf"))
            expect = set(d.argsort()[:5].tolist())
            assert set(got[b, q].nonzero().squeeze(1).tolist()) == expect


def nms_case():
    """8 modes (given shuffled): endpoints on the x axis and probabilities chosen so the order is known.

    Sorted: A .30 @0, B .20 @1 (covered by A), C .15 @10, D .12 @11 (covered by C), E .10 @20,
    F .08 @22.5 (exactly 2.5 from E: not covered, the test is strict), G .03 @40, H .02 @50.
    NMS keeps A, C, E, F, G, H.
    """
    xs = torch.tensor([0.0, 1.0, 10.0, 11.0, 20.0, 22.5, 40.0, 50.0])
    p = torch.tensor([0.30, 0.20, 0.15, 0.12, 0.10, 0.08, 0.03, 0.02])
    shuffle = torch.tensor([5, 2, 7, 0, 3, 6, 1, 4])
    T = 4
    trajs = torch.zeros(1, 8, T, 5)
    trajs[0, :, :, 0] = xs[shuffle, None] * torch.linspace(0.25, 1, T)  # endpoint = xs at the last step
    trajs[0, :, 1, 1] = 100.0  # a far-off earlier step must not matter, only the endpoint
    return trajs, p[shuffle][None], shuffle


def test_nms_selection_order_and_scores():
    trajs, p, shuffle = nms_case()
    inverse = torch.argsort(shuffle)  # inverse[j] = position of sorted mode j in the input
    kept_trajs, raw, idx = batch_nms(trajs, p, 6, 2.5, renormalize=False)
    assert idx[0].tolist() == inverse[[0, 2, 4, 5, 6, 7]].tolist()
    torch.testing.assert_close(raw[0], torch.tensor([0.30, 0.15, 0.10, 0.08, 0.03, 0.02]))
    torch.testing.assert_close(kept_trajs[0], trajs[0, idx[0]])
    _, renorm, idx2 = batch_nms(trajs, p, 6, 2.5, renormalize=True)
    assert torch.equal(idx, idx2)
    torch.testing.assert_close(renorm, raw / raw.sum())
    assert renorm.sum().item() == pytest.approx(1.0)


def test_nms_falls_back_to_the_best_suppressed_modes():
    trajs = torch.zeros(2, 4, 3, 7)
    trajs[:, :, -1, 0] = torch.tensor([0.0, 1.0, 50.0, 51.0])
    p = torch.tensor([[0.4, 0.3, 0.2, 0.1], [0.1, 0.2, 0.3, 0.4]])
    _, scores, idx = batch_nms(trajs, p, 4, 2.5, renormalize=False)
    assert idx[0].tolist() == [0, 2, 1, 3]  # both clusters, then the suppressed in score order
    assert idx[1].tolist() == [3, 1, 2, 0]
    torch.testing.assert_close(scores[0], torch.tensor([0.4, 0.2, 0.3, 0.1]))


def test_select_nms_and_select_top():
    trajs, p, shuffle = nms_case()
    pred = Prediction(trajs=trajs, logits=p.log() + 3.0, anchors=torch.randn(8, 2))
    sel = select_nms(pred, 6, 2.5, renormalize=True)
    assert sel.trajs.shape == (1, 6, 4, 5) and sel.probs.sum().item() == pytest.approx(1.0)
    raw = select_nms(pred, 6, 2.5, renormalize=False)
    assert raw.probs.sum().item() == pytest.approx(0.68, abs=1e-5)
    _, _, idx = batch_nms(trajs, p, 6)
    torch.testing.assert_close(sel.anchors[0], pred.anchors[idx[0]])
    top = select_top(pred, 6)
    assert sorted(top.logits[0].tolist(), reverse=True) == top.logits[0].tolist()
    torch.testing.assert_close(top.probs, torch.softmax(top.logits, -1))
    six = Prediction(trajs=trajs[:, :6], logits=p[:, :6])
    same = select_top(six, 6)
    assert same.trajs is six.trajs and torch.allclose(same.probs, torch.softmax(p[:, :6], -1))


def _attention_inputs(dtype=torch.float64):
    g = torch.Generator().manual_seed(3)
    B, H, N, E = 2, 3, 20, 8
    pos = torch.randn(B, N, 2, generator=g) * 5
    valid = torch.rand(B, N, generator=g) > 0.25
    valid[1, 3:] = False  # fewer valid tokens than neighbours: padded neighbour lists
    qkv = [torch.randn(B, H, N, E, generator=g, dtype=dtype).requires_grad_() for _ in range(3)]
    return pos, valid, qkv


def test_gathered_attention_equals_the_dense_mask_path_with_gradients():
    pos, valid, (q, k, v) = _attention_inputs()
    idx, ok = knn_neighbors(pos, valid, 6)
    for lists in ((idx, ok), (torch.cat([idx, idx[..., :2]], -1), torch.cat([ok, ok[..., :2]], -1))):  # + repeats
        dense = local_attention(q, k, v, *lists)
        gathered = gathered_attention(q, k, v, *lists)
        torch.testing.assert_close(gathered, dense, atol=1e-10, rtol=1e-10)
        w = torch.randn_like(dense)
        g_dense = torch.autograd.grad((dense * w).sum(), (q, k, v))
        g_gath = torch.autograd.grad((gathered * w).sum(), (q, k, v))
        for a, b in zip(g_gath, g_dense):
            torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-10)


def test_gathered_attention_dropout_is_seeded_and_backward_replays_it():
    pos, valid, (q, k, v) = _attention_inputs(torch.float32)
    idx, ok = knn_neighbors(pos, valid, 6)
    outs, grads = [], []
    for seed in (0, 0, 1):
        torch.manual_seed(seed)
        out = gathered_attention(q, k, v, idx, ok, dropout_p=0.5)
        outs.append(out)
        grads.append(torch.autograd.grad(out.sum(), q)[0])
    assert torch.isfinite(outs[0]).all()
    assert torch.equal(outs[0], outs[1]) and torch.equal(grads[0], grads[1])
    assert not torch.equal(outs[0], outs[2])
    assert not torch.allclose(outs[0], gathered_attention(q, k, v, idx, ok))
    # the recomputed backward uses the forward's dropout mask: compare with the un-checkpointed graph
    torch.manual_seed(0)
    ref = _gathered(q, k, v, idx, unique_neighbors(idx, ok), 0.5)
    torch.testing.assert_close(ref, outs[0])
    torch.testing.assert_close(torch.autograd.grad(ref.sum(), q)[0], grads[0])
