"""The plain-MLP reference model: shapes, the map points it reads, the metre scale, and it learns."""

import pytest
import torch

from unitraj_awta.data.batch import random_batch
from unitraj_awta.losses import WTA, MultiHypothesisLoss
from unitraj_awta.models.mlp_reference import MLPReference
from unitraj_awta.module import loss_inputs


def model(**kw) -> MLPReference:
    torch.manual_seed(0)
    return MLPReference(agent_feat_dim=39, past_len=21, future_len=60, hidden=64, **kw)


def test_shapes_and_inputs():
    m = model(num_polylines=8, num_points=30, point_stride=5)
    batch = random_batch(batch_size=3, num_polylines=5, num_points=20)  # fewer than read: padded
    x = m.inputs(batch)
    assert x.shape == (3, 21 * 39 + 8 * 6 * 2)
    # the map part holds the x, y of points 0, 5, 10, 15 of each polyline (masked), then zeros
    mp = (batch.map_feats[..., 0:2] * batch.map_mask[..., None])[:, :, ::5]
    got = x[:, 21 * 39:].view(3, 8, 6, 2)
    torch.testing.assert_close(got[:, :5, :4], mp)
    assert (got[:, 5:] == 0).all() and (got[:, :, 4:] == 0).all()
    pred = m(batch)
    assert pred.trajs.shape == (3, 6, 60, 5) and pred.logits.shape == (3, 6)
    assert m.select_modes(pred, 6).probabilities().sum(-1).allclose(torch.ones(3))
    with pytest.raises(ValueError, match="past_len"):
        MLPReference(agent_feat_dim=39, past_len=11, future_len=60)(batch)


def test_positions_are_scaled_to_metres():
    a, b = model(position_scale=10.0).eval(), model(position_scale=1.0).eval()
    b.load_state_dict(a.state_dict())
    batch = random_batch(batch_size=2)
    pa, pb = a(batch), b(batch)
    torch.testing.assert_close(pa.trajs[..., 0:2], 10 * pb.trajs[..., 0:2])
    torch.testing.assert_close(pa.trajs[..., 2:], pb.trajs[..., 2:])


@pytest.mark.slow  # among the longest of the suite (--durations); CI runs it
def test_fits_a_batch_with_wta():
    m = model(num_polylines=16)
    batch = random_batch(batch_size=8, seed=1)
    loss_fn = MultiHypothesisLoss(WTA(), regression="l2")
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        loss, parts = loss_fn(**loss_inputs(m(batch), batch))
        first = float(parts["reg"]) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(parts["reg"]) < 0.3 * first


def test_config_composes_and_builds():
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from unitraj_awta.optim import network_config

    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(str(conf), version_base="1.3"):
        cfg = compose("train", ["model=mlp_reference", "loss=wta", "loss.regression=l2"])
    m = instantiate(network_config(cfg.model))
    assert isinstance(m, MLPReference) and m.num_polylines == 64 and m.position_scale == 10.0
    assert cfg.model.optimizer._target_ == "torch.optim.AdamW"
    pred = m(random_batch(batch_size=2, num_points=30))
    assert pred.trajs.shape == (2, 6, 60, 5)
