"""MTR specifics: intention points (k-means, file, CLI), per-type queries, locality of the map context."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from tests.helpers.model_builders import build, intention_file
from unitraj_awta.data.batch import random_batch
from unitraj_awta.models import MTR
from unitraj_awta.models.intention_points import (
    FROZEN_SIX_VEHICLE,
    compute_intention_points,
    derive_six,
    load_intention_points,
    resolve_intention_points,
    save_intention_points,
)
from unitraj_awta.scene import ObjectType


def clustered(centres, n=50, seed=0, spread=0.5):
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(c, spread, size=(n, 2)) for c in centres])


def test_kmeans_recovers_centres_per_type_and_is_deterministic():
    veh = [(0, 0), (40, 5), (80, -5)]
    ped = [(2, 2), (-3, 4), (5, -6)]
    ends = np.concatenate([clustered(veh), clustered(ped, seed=1), clustered([(9, 9)], n=2, seed=2)])
    types = np.array([ObjectType.VEHICLE] * 150 + [ObjectType.PEDESTRIAN] * 150 + [ObjectType.CYCLIST] * 2)
    with pytest.warns(UserWarning, match="CYCLIST"):
        pts = compute_intention_points(ends, types, 3, seed=7)
    assert set(pts) == {"VEHICLE", "PEDESTRIAN"}  # 2 cyclists < k: left out
    for name, truth in (("VEHICLE", veh), ("PEDESTRIAN", ped)):
        assert pts[name].shape == (3, 2) and pts[name].dtype == np.float32
        d = np.linalg.norm(pts[name][:, None] - np.array(truth)[None], axis=-1)
        assert d.min(0).max() < 0.3  # every true centre has a found centre next to it
    with pytest.warns(UserWarning):
        again = compute_intention_points(ends, types, 3, seed=7)
    assert all(np.array_equal(pts[n], again[n]) for n in pts)


def test_derive_six_gives_cluster_means():
    groups = [(0, 0), (30, 0), (60, 10), (90, -10), (120, 0), (150, 20)]
    pts64 = clustered(groups, n=10, seed=3, spread=1.0)[:64]
    six = derive_six(pts64)
    assert six.shape == (6, 2)
    means = np.stack([pts64[i * 10:(i + 1) * 10].mean(0) for i in range(6)])
    d = np.linalg.norm(six[:, None] - means[None], axis=-1)
    np.testing.assert_allclose(d.min(1), 0, atol=1e-4)  # exactly the group means, in some order
    assert np.array_equal(derive_six(pts64), six)


def test_file_roundtrip_and_resolution(tmp_path):
    path = tmp_path / "points"  # no .npz suffix: must be written at exactly this path
    save_intention_points(path, {"VEHICLE": np.ones((64, 2)), "CYCLIST": np.zeros((64, 2))})
    loaded = load_intention_points(path)
    assert set(loaded) == {"VEHICLE", "CYCLIST"} and loaded["VEHICLE"].shape == (64, 2)
    assert resolve_intention_points(str(path), 64)["CYCLIST"].shape == (64, 2)
    assert resolve_intention_points(FROZEN_SIX_VEHICLE.tolist(), 6)["VEHICLE"].shape == (6, 2)
    with pytest.raises(ValueError, match="python -m data_prep intention-points"):
        resolve_intention_points(None, 64)
    with pytest.raises(FileNotFoundError, match="python -m data_prep intention-points"):
        resolve_intention_points(str(tmp_path / "missing.npz"), 64)
    with pytest.raises(ValueError, match="--k 32"):
        resolve_intention_points(str(path), 32)


def test_cli_on_a_synthetic_cache(tmp_path, capsys):
    from data_prep.__main__ import main as prep
    from data_prep.intention_points import main

    assert prep(["synthetic", "--output", str(tmp_path / "cache"), "--num-scenes", "12", "--no-progress"]) in (0, None)
    out_a, out_b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert main(["--cache", str(tmp_path / "cache"), "--k", "4", "--output", str(out_a), "--seed", "1"]) == 0
    assert main(["--cache", str(tmp_path / "cache"), "--k", "4", "--output", str(out_b), "--seed", "1"]) == 0
    a, b = load_intention_points(out_a), load_intention_points(out_b)
    assert a["VEHICLE"].shape == (4, 2)
    assert all(np.array_equal(a[n], b[n]) for n in a)
    assert "wrote" in capsys.readouterr().out


def test_mtr_nms_needs_a_file_and_says_how_to_make_it():
    from hydra.errors import InstantiationException

    with pytest.raises(InstantiationException, match="python -m data_prep intention-points"):
        build("mtr_nms")  # hydra wraps the model's ValueError, keeping its message
    with pytest.raises(ValueError, match="python -m data_prep intention-points"):
        MTR(39, 29, 21, 60, intention_points=None, num_queries=64)


def test_queries_follow_each_samples_object_type(tmp_path):
    path = tmp_path / "p.npz"
    save_intention_points(path, {"VEHICLE": np.full((64, 2), 5.0), "PEDESTRIAN": np.full((64, 2), -1.0)})
    model = build("mtr_tiny", intention_points=str(path), num_queries=64).eval()
    batch = replace(random_batch(3, 4, 6, 4), object_type=torch.tensor([1, 2, 3]))
    with torch.no_grad():
        pred = model(batch)
    assert (pred.anchors[0] == 5).all() and (pred.anchors[1] == -1).all()
    assert (pred.anchors[2] == 5).all()  # no CYCLIST points in the file: VEHICLE's


def test_six_query_mtr_derives_its_centres_from_a_64_point_file(tmp_path):
    path = intention_file(tmp_path / "p64.npz")
    model = build("mtr_tiny", intention_points=str(path))
    expect = derive_six(load_intention_points(path)["VEHICLE"])
    np.testing.assert_allclose(model.intention_points[ObjectType.VEHICLE].numpy(), expect)


def test_nms_variant_selects_six_with_renormalised_or_raw_scores(tmp_path):
    path = str(intention_file(tmp_path / "p64.npz"))
    batch = random_batch(2, 5, 10, 4, seed=1)
    probs = {}
    for renorm in (True, False):
        model = build("mtr_tiny", intention_points=path, num_queries=64, nms=True, renormalize=renorm).eval()
        with torch.no_grad():
            sel = model.select_modes(model(batch), 6)
        assert sel.trajs.shape == (2, 6, 60, 7)
        probs[renorm] = sel.probs.sum(-1)
    torch.testing.assert_close(probs[True], torch.ones(2))
    assert (probs[False] < 1).all()


def test_far_polylines_outside_every_neighbourhood_do_not_matter():
    """Local attention (k-NN) and the dynamic map collection keep MTR's context local: a polyline far
    from every token and every query's trajectory cannot change the prediction, a near one does."""
    model = build("mtr_tiny", encoder_knn=4, num_base_polylines=4, num_waypoint_polylines=4).eval()
    batch = random_batch(2, 5, 16, 4, seed=2)
    map_mask = torch.ones_like(batch.map_mask)
    feats = torch.randn(batch.map_feats.shape, generator=torch.Generator().manual_seed(0))
    feats[..., 0:2] *= 10
    feats[:, 15, :, 0:2] += 5000.0  # polyline 15 is far from everything
    base = replace(batch, map_mask=map_mask, map_feats=feats)

    def with_changed(line):
        f = feats.clone()
        f[:, line, :, 2:] += 3.0  # same position, other features
        return replace(base, map_feats=f)

    with torch.no_grad():
        ref = model(base)
        far, near = model(with_changed(15)), model(with_changed(slice(0, 15)))
    torch.testing.assert_close(far.trajs, ref.trajs)
    torch.testing.assert_close(far.dense_future, ref.dense_future)
    assert not torch.allclose(near.trajs, ref.trajs)


def test_map_collection_follows_each_layers_predicted_trajectory(monkeypatch):
    import unitraj_awta.models.mtr_decoder as dec

    calls = []
    real = dec.nearest_to_waypoints

    def spy(map_pos, map_valid, waypoints, k, **kw):
        calls.append((waypoints.clone(), k))
        return real(map_pos, map_valid, waypoints, k, **kw)

    monkeypatch.setattr(dec, "nearest_to_waypoints", spy)
    model = build("mtr_tiny").eval()
    with torch.no_grad():
        pred = model(random_batch(2, 5, 30, 4, seed=3))
    base, *layers = calls
    assert base[1] == 64 and base[0].shape == (2, 1, 1, 2)  # the map centre offset, num_base_polylines
    torch.testing.assert_close(base[0][0, 0, 0], torch.tensor([30.0, 0.0]))
    assert len(layers) == 6 and all(k == 32 for _, k in layers)
    torch.testing.assert_close(layers[0][0], pred.anchors[:, :, None, :])
    for i in range(1, 6):
        torch.testing.assert_close(layers[i][0], pred.layer_trajs[i - 1][..., 0:2])


def _mode_spread(model, batch) -> list[float]:
    """Mean over samples of the std over modes of each decoder layer's endpoints (m)."""
    with torch.no_grad():
        pred = model.eval()(batch)
    return [float(t[:, :, -1, 0:2].std(dim=1).mean()) for t in pred.layer_trajs]


def test_zero_query_content_starts_the_modes_together_and_random_apart():
    batch = random_batch(8, num_agents=6, num_polylines=24, num_points=20, seed=3)
    zeros = _mode_spread(build("mtr_tiny", seed=0), batch)
    rand = _mode_spread(build("mtr_tiny", seed=0, query_init="random"), batch)
    # MTR's zero content: the 6 queries differ only in their attention logits, so the last layer's
    # endpoints start within centimetres; learned random content starts them apart
    assert zeros[-1] < 0.05
    assert rand[-1] > 10 * zeros[-1]
    assert build("mtr_tiny", query_init="random").decoder.query_content.shape == (6, 48)
    from unitraj_awta.models.mtr_decoder import MTRDecoder

    with pytest.raises(ValueError, match="query_init"):
        MTRDecoder(16, 5, dim=16, map_dim=16, num_heads=2, query_init="learned")


def test_traj_scale_multiplies_metres_and_velocities_only():
    from unitraj_awta.models.mtr_decoder import DenseFutureHead, channel_scale

    assert channel_scale(10.0).tolist() == [10.0, 10.0, 1.0, 1.0, 1.0, 10.0, 10.0]
    heads = []
    for scale in (1.0, 10.0):
        torch.manual_seed(0)
        heads.append(DenseFutureHead(16, 5, traj_scale=scale))
    feat, pos = torch.randn(2, 3, 16), torch.randn(2, 3, 2) * 20
    valid = torch.ones(2, 3, dtype=torch.bool)
    (_, d1), (_, d10) = (h(feat, pos, valid) for h in heads)
    off1, off10 = d1[..., 0:2] - pos[:, :, None], d10[..., 0:2] - pos[:, :, None]
    torch.testing.assert_close(off10, 10 * off1, rtol=1e-5, atol=1e-4)  # offsets from the current position
    torch.testing.assert_close(d10[..., 2:5], d1[..., 2:5])  # log sigma, rho untouched
    torch.testing.assert_close(d10[..., 5:7], 10 * d1[..., 5:7], rtol=1e-5, atol=1e-4)


def test_dense_future_head_sees_only_valid_agents():
    """The head's batch norm is computed over the valid agents (as MTR): padding cannot shift it."""
    from unitraj_awta.models.mtr_decoder import DenseFutureHead

    torch.manual_seed(0)
    head = DenseFutureHead(16, 5, norm="batch").train()
    feat, pos = torch.randn(2, 4, 16), torch.randn(2, 4, 2) * 20
    valid = torch.tensor([[True, True, False, True], [True, False, False, True]])
    junk_feat, junk_pos = feat.clone(), pos.clone()
    junk_feat[~valid], junk_pos[~valid] = 1e3, -1e3
    (f1, d1), (f2, d2) = head(feat, pos, valid), head(junk_feat, junk_pos, valid)
    torch.testing.assert_close(f1, f2)
    torch.testing.assert_close(d1, d2)
    assert (d1[~valid] == 0).all() and (f1[~valid] == 0).all() and (d1[valid] != 0).any()


def test_mtr_norms_are_batch_as_mtr_or_layer_on_request():
    from unitraj_awta.models.layers import RowBatchNorm

    def kinds(model):
        return {type(m) for m in model.modules() if isinstance(m, (RowBatchNorm, torch.nn.LayerNorm))}

    mtr = build("mtr_tiny")
    assert {type(m) for m in mtr.encoder.agent_encoder.modules()} >= {RowBatchNorm}
    for part in (mtr.decoder.fusion, mtr.decoder.reg_heads, mtr.decoder.cls_heads, mtr.decoder.query_mlp,
                 mtr.decoder.dense.head):
        assert kinds(part) == {RowBatchNorm}
    layer = build("mtr_tiny", polyline_norm="layer", mlp_norm="layer")
    assert RowBatchNorm not in kinds(layer)
    # the attention layers keep their LayerNorms either way
    assert torch.nn.LayerNorm in kinds(mtr.decoder.agent_layers)


@pytest.mark.parametrize("detach", [False, True])
def test_query_centre_passes_gradient_to_the_previous_endpoint_unless_detached(detach):
    """MTR feeds each layer's predicted endpoint, undetached, into the next layer's query centre: the
    next layer's loss then trains the previous layer's head through that one step. `detach_query_center`
    cuts exactly that path (the map collection's waypoints are index-based and carry none either way)."""
    torch.manual_seed(0)
    model = build("mtr_tiny", seed=0, detach_query_center=detach).train()
    pred = model(random_batch(4, num_agents=5, num_polylines=16, num_points=20, seed=4))
    head0 = list(model.decoder.reg_heads[0].parameters())
    grads = torch.autograd.grad(pred.layer_trajs[1][..., 0:2].square().sum(), head0, allow_unused=True,
                                retain_graph=True)
    reached = any(g is not None and g.abs().sum() > 0 for g in grads)
    assert reached is not detach
    # layer 0's own output still trains its head
    own = torch.autograd.grad(pred.layer_trajs[0][..., 0:2].square().sum(), head0, allow_unused=True)
    assert all(g is not None and g.abs().sum() > 0 for g in own[-2:])
