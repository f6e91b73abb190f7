"""The network's length unit (`models/units.py`): a reparameterisation, identity at the paper's 1 m."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from tests.helpers.model_builders import build
from unitraj_awta.data.batch import random_batch
from unitraj_awta.data.features import MAP_LENGTH_COLUMNS, agent_length_columns
from unitraj_awta.models.units import LengthUnit


def test_unit_one_is_the_identity_and_keeps_the_tensor():
    unit = LengthUnit(1.0, 39, 29, 21)
    x = torch.randn(2, 3, 39)
    assert unit.agents(x) is x and unit.positions_to_metres(x) is x


def test_length_columns_are_positions_sizes_velocities_and_accelerations():
    cols = agent_length_columns(21)
    # 0:3 x y z, 3:6 sizes, 35:37 vx vy, 37:39 ax ay (docs/method.md §8); sin/cos, time and one-hots are not
    assert cols == [0, 1, 2, 3, 4, 5, 35, 36, 37, 38]
    assert MAP_LENGTH_COLUMNS == [0, 1, 2, 6, 7, 8]
    unit = LengthUnit(10.0, 39, 29, 21)
    feats = torch.ones(39)
    out = unit.agents(feats)
    assert torch.allclose(out[cols], torch.full((10,), 0.1))
    assert torch.equal(out[[c for c in range(39) if c not in cols]], torch.ones(29))
    trajs = torch.ones(4, 5)
    assert torch.equal(unit.positions_to_metres(trajs)[:, :2], torch.full((4, 2), 10.0))
    assert torch.equal(unit.positions_to_metres(trajs)[:, 2:], torch.ones(4, 3))


@pytest.mark.parametrize("scale", [0.0, -2.0])
def test_non_positive_unit_is_refused(scale):
    with pytest.raises(ValueError, match="position_scale"):
        LengthUnit(scale, 39, 29, 21)


def test_wayformer_in_decametres_is_the_metre_network_on_rescaled_inputs():
    """Same weights: the 10 m network on a batch == the 1 m network on the batch's lengths / 10, outputs x 10."""
    batch = random_batch(batch_size=3, num_agents=4, num_polylines=5, num_points=6, seed=1)
    metres = build("wayformer_tiny", seed=0, position_scale=1.0).eval()
    deca = build("wayformer_tiny", seed=0, position_scale=10.0).eval()
    assert set(deca.state_dict()) == set(metres.state_dict())  # no new weights: checkpoints stay compatible
    deca.load_state_dict(metres.state_dict())
    a = batch.agent_feats.clone()
    a[..., agent_length_columns(21)] /= 10.0
    m = batch.map_feats.clone()
    m[..., MAP_LENGTH_COLUMNS] /= 10.0
    with torch.no_grad():
        ref = metres(replace(batch, agent_feats=a, map_feats=m))
        out = deca(batch)
    assert torch.allclose(out.trajs[..., :2], 10.0 * ref.trajs[..., :2], atol=1e-4)
    assert torch.allclose(out.trajs[..., 2:], ref.trajs[..., 2:], atol=1e-5)
    assert torch.allclose(out.logits, ref.logits, atol=1e-5)
    # and the unit matters: the same weights in metres give other outputs
    with torch.no_grad():
        assert not torch.allclose(metres(batch).trajs, out.trajs, atol=1e-2)


def test_tiny_wayformer_config_works_in_decametres_and_the_paper_one_in_metres():
    assert build("wayformer_tiny").unit.scale == 10.0
    assert build("wayformer", num_decoder_layers=1).unit.scale == 1.0
