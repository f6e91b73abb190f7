"""Metrics against av2's reference implementation, and the epoch aggregation (docs/method.md §4)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from av2.datasets.motion_forecasting.eval import metrics as av2m

from unitraj_awta.data.batch import random_batch
from unitraj_awta.data.labels import KALMAN_BUCKETS, kalman_bucket
from unitraj_awta.metrics import (
    ForecastEvaluator,
    ForecastingMetrics,
    forecasting_metrics,
    kalman_bucket_index,
)


def _random(B=40, K=6, T=60, seed=0, gaps=True):
    g = np.random.default_rng(seed)
    gt = np.cumsum(g.normal(size=(B, T, 2)), axis=1)
    pred = gt[:, None] + g.normal(scale=2.0, size=(B, K, T, 2)) * np.linspace(0.1, 2, T)[:, None]
    logits = g.normal(size=(B, K))
    probs = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
    valid = g.random((B, T)) > 0.2 if gaps else np.ones((B, T), bool)
    valid[:, 0] = True
    return pred, probs, gt, valid


def _ref(pred, probs, gt, valid, thr=2.0):
    """av2's per-actor functions on the valid steps of each sample."""
    rows = []
    for p, pr, y, v in zip(pred, probs, gt, valid):
        ps, ys = p[:, v], y[v]
        ade, fde = av2m.compute_ade(ps, ys), av2m.compute_fde(ps, ys)
        brier = av2m.compute_brier_fde(ps, ys, pr)
        j = int(np.argmin(fde))
        rows.append({"minADE": ade.min(), "minFDE": fde.min(), "brier_minFDE": brier[j],
                     "miss": float(av2m.compute_is_missed_prediction(ps, ys, thr)[j]),
                     "wADE": float((pr * ade).sum()), "wFDE": float((pr * fde).sum())})
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


@pytest.mark.parametrize("gaps", [False, True])
def test_agrees_with_av2_on_random_predictions(gaps):
    pred, probs, gt, valid = _random(gaps=gaps)
    ours = forecasting_metrics(torch.from_numpy(pred), torch.from_numpy(probs), torch.from_numpy(gt),
                               torch.from_numpy(valid))
    ref = _ref(pred, probs, gt, valid)
    for k, v in ref.items():
        np.testing.assert_allclose(ours[k].numpy(), v, atol=1e-6, rtol=0, err_msg=k)
    # float32 inputs are upcast: still within 1e-6 of the float64 reference up to input rounding
    ours32 = forecasting_metrics(*(torch.from_numpy(a).float() for a in (pred, probs, gt)), torch.from_numpy(valid))
    np.testing.assert_allclose(ours32["minFDE"].numpy(), ref["minFDE"], rtol=1e-5)


def test_fde_at_last_valid_step_miss_strict_and_ties_first_index():
    T = 5
    gt = torch.zeros(1, T, 2)
    valid = torch.tensor([[True, True, True, False, False]])
    pred = torch.zeros(1, 3, T, 2)
    pred[0, 0, 2] = torch.tensor([2.0, 0.0])  # exactly 2 m at the last valid step: not a miss (strict >)
    pred[0, 1, 2] = torch.tensor([0.0, 2.0])  # tie with mode 0: brier uses mode 0 (first index)
    pred[0, 2, 2] = torch.tensor([3.0, 0.0])
    pred[0, :, 3:] = 100.0  # invalid steps are ignored
    probs = torch.tensor([[0.2, 0.7, 0.1]])
    m = forecasting_metrics(pred, probs, gt, valid)
    assert m["minFDE"].item() == pytest.approx(2.0)
    assert m["miss"].item() == 0.0
    assert m["brier_minFDE"].item() == pytest.approx(2.0 + 0.8**2)
    assert m["minADE"].item() == pytest.approx(2.0 / 3)
    assert m["wFDE"].item() == pytest.approx(0.2 * 2 + 0.7 * 2 + 0.1 * 3)
    m2 = forecasting_metrics(pred, probs, gt, valid, miss_threshold=1.999)
    assert m2["miss"].item() == 1.0


def test_aggregation_is_sum_and_count_and_skips_invalid():
    pred, probs, gt, valid = _random(B=10, seed=3)
    valid[4] = False  # no ground truth: NaN, not counted
    vals = forecasting_metrics(*(torch.from_numpy(a) for a in (pred, probs, gt, valid)))
    assert torch.isnan(vals["minADE"][4])
    metric = ForecastingMetrics()
    # uneven "batches" (as uneven DDP shards would be): the result is the per-sample mean, not a mean of means
    metric.update({k: v[:3] for k, v in vals.items()})
    metric.update({k: v[3:] for k, v in vals.items()}, keep=torch.tensor([True] * 6 + [False]))
    out = metric.compute()
    use = [i for i in range(10) if i not in (4, 9)]
    assert out["count"] == 8
    assert out["minADE6"] == pytest.approx(vals["minADE"][use].mean().item(), rel=1e-12)
    assert out["miss_rate"] == pytest.approx(vals["miss"][use].mean().item(), rel=1e-12)
    assert set(out) == {"minADE6", "minFDE6", "miss_rate", "brier_minFDE6", "wADE6", "wFDE6", "count"}


def test_breakdowns_by_object_trajectory_and_kalman():
    batch = random_batch(batch_size=6, future_len=12, seed=1)
    batch.object_type = torch.tensor([1, 1, 2, 3, 1, 2])
    batch.trajectory_type = torch.tensor([0, 1, 4, 4, 7, 0])
    batch.kalman_difficulty = torch.tensor([0.0, 29.99, 30.0, 59.9, 60.0, 500.0])
    pred = batch.target[:, None, :, 0:2].repeat(1, 6, 1, 1) + torch.randn(6, 6, 12, 2)
    probs = torch.softmax(torch.randn(6, 6), -1)
    ev = ForecastEvaluator(breakdowns=True)
    vals = ev.update(pred, probs, batch)
    out = ev.compute()
    assert out["count"] == 6
    assert out["object_type/VEHICLE/count"] == 3 and out["object_type/PEDESTRIAN/count"] == 2
    assert out["object_type/CYCLIST/minFDE6"] == pytest.approx(vals["minFDE"][3].item())
    assert out["trajectory_type/LEFT_TURN/count"] == 2 and "trajectory_type/STRAIGHT_LEFT/count" not in out
    assert out["trajectory_type/RIGHT_U_TURN/minADE6"] == pytest.approx(vals["minADE"][4].item())
    assert [out[f"kalman/{n}/count"] for n, _, _ in KALMAN_BUCKETS] == [2, 2, 2]
    names = [n for n, _, _ in KALMAN_BUCKETS]
    idx = kalman_bucket_index(batch.kalman_difficulty)
    assert [names[i] for i in idx] == [kalman_bucket(float(x)) for x in batch.kalman_difficulty]
    ev.reset()
    assert ev.compute()["count"] == 0


def test_effective_hypotheses_counts_how_many_modes_win():
    from unitraj_awta.metrics import effective_hypotheses

    assert effective_hypotheses(torch.tensor([5.0, 0, 0, 0, 0, 0])) == pytest.approx(1.0)
    assert effective_hypotheses(torch.ones(6)) == pytest.approx(6.0)
    assert effective_hypotheses(torch.tensor([2.0, 1, 1, 0, 0, 0])) == pytest.approx(2 ** 1.5)
    assert math.isnan(effective_hypotheses(torch.zeros(6)))


def test_evaluator_reports_the_winner_histogram_of_the_kept_samples_with_ground_truth():
    """eff_hyp counts the mode of least FDE per sample; padding rows (keep=False) and samples without a
    valid step are not counted, and reset clears it."""
    T = 4
    batch = SimpleNamespace(target=torch.zeros(4, T, 5), target_mask=torch.ones(4, T, dtype=torch.bool))
    batch.target_mask[3] = False  # no ground truth
    pred = torch.full((4, 6, T, 2), 10.0)
    for b, k in enumerate([0, 0, 1, 2]):
        pred[b, k] = 0.0  # mode k is exact for sample b
    probs = torch.full((4, 6), 1 / 6)
    ev = ForecastEvaluator()
    vals = ev.update(pred, probs, batch, keep=torch.tensor([True, True, True, True]))
    assert vals["winner"][:3].tolist() == [0.0, 0.0, 1.0] and math.isnan(vals["winner"][3])
    assert ev.compute()["eff_hyp"] == pytest.approx(math.exp(-(2 / 3 * math.log(2 / 3) + 1 / 3 * math.log(1 / 3))))
    ev.reset()
    ev.update(pred, probs, batch, keep=torch.tensor([True, False, True, True]))
    assert ev.compute()["eff_hyp"] == pytest.approx(2.0)  # winners 0 and 1, once each
