"""Free-hypothesis annealing (no network): where aWTA's hypotheses split, against the futures' spread."""

import math

import pytest
import torch

from studies.free_hypotheses import anneal, futures_spread, split_temperature, temperatures


def fan(scale: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """[1, 5, 8, 2] five straight-line futures fanned over 60 degrees, unequal probabilities."""
    angles = torch.tensor([-0.5, -0.25, 0.0, 0.25, 0.5], dtype=torch.float64)
    t = torch.linspace(0.1, 1.0, 8, dtype=torch.float64)
    xy = torch.stack([torch.cos(angles)[:, None] * t, torch.sin(angles)[:, None] * t], -1) * 20.0 * scale
    prob = torch.tensor([0.1, 0.2, 0.4, 0.2, 0.1], dtype=torch.float64)
    return xy[None], prob[None]


def test_split_temperature_is_of_the_order_of_the_spread_and_scales_with_it():
    levels = temperatures(40.0, 0.05, 0.85)
    splits = []
    for scale in (1.0, 3.0):
        xy, prob = fan(scale)
        spread = futures_spread(xy, prob)
        run = anneal(xy, prob, [T * scale for T in levels], method="awta", regression="squared_l2",
                     init_noise=0.01 * scale)
        T_split = float(split_temperature([T * scale for T in levels], run["spread"], spread)[0])
        assert 0.2 < T_split / float(spread[0]) < 2.0, (T_split, float(spread[0]))
        # above the split the hypotheses stay together: at the first (hottest) level they have not moved apart
        assert float(run["spread"][0, 0]) < 0.05 * float(spread[0])
        splits.append(T_split)
    # a scale-free rule: three times the spread, three times the split temperature
    assert splits[1] / splits[0] == pytest.approx(3.0, rel=0.2)


def test_annealing_ends_on_the_futures_and_wta_from_a_collapse_does_worse():
    xy, prob = fan()
    levels = temperatures(40.0, 0.05, 0.85)
    awta = anneal(xy, prob, levels, num_hyp=6, method="awta", regression="squared_l2")
    wta = anneal(xy, prob, levels, num_hyp=6, method="wta", regression="squared_l2")
    # 6 hypotheses for 5 futures: annealed, every future gets one; WTA from the collapse leaves one out
    assert float(awta["distortion"][-1, 0]) < 0.01
    assert float(wta["distortion"][-1, 0]) > 0.2
    assert not math.isnan(float(wta["distortion"][-1, 0]))


def test_split_temperature_nan_when_no_split():
    spread = torch.zeros(3, 2)
    T = split_temperature([4.0, 2.0, 1.0], spread, torch.ones(2))
    assert torch.isnan(T).all()
    spread[1:, 0] = 0.5
    T = split_temperature([4.0, 2.0, 1.0], spread, torch.ones(2))
    assert float(T[0]) == 2.0 and torch.isnan(T[1])
