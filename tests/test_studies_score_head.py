"""The score-head probe of the many-query baseline: the head's ranking against the Bayes ranking of the
generator's futures."""

import math

import numpy as np
import pytest
import torch

from studies.score_head import bayes_anchor_probs, nearest_anchor, ranking_stats

ANCHORS = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [-10.0, 0.0]])


def test_bayes_probs_sum_the_futures_per_nearest_anchor():
    ends = np.array([[9.0, 1.0], [11.0, -1.0], [1.0, 9.0], [-30.0, 0.0]])
    prob = np.array([0.3, 0.2, 0.4, 0.1])
    np.testing.assert_allclose(bayes_anchor_probs(ends, prob, ANCHORS), [0.0, 0.5, 0.4, 0.1])
    assert nearest_anchor(np.array([[4.0, 0.0], [6.0, 0.0]]), ANCHORS).tolist() == [0, 1]


def test_ranking_stats_score_the_true_anchor_in_each_ranking():
    bayes = torch.tensor([[0.0, 0.5, 0.4, 0.1], [0.0, 0.5, 0.4, 0.1]])
    # sample 0: the head prefers anchor 3 then 2; sample 1: the head agrees with the Bayes ranking
    logits = torch.tensor([[0.0, -5.0, 1.0, 2.0], [0.0, 3.0, 2.0, 1.0]])
    true = torch.tensor([1, 2])
    st = ranking_stats(logits, bayes, true, top=2)
    assert st["head_top1"].tolist() == [False, False] and st["bayes_top1"].tolist() == [True, False]
    assert st["head_topk"].tolist() == [False, True] and st["bayes_topk"].tolist() == [True, True]
    # head's top 2: {3, 2} vs Bayes {1, 2} -> 1 of 2; {1, 2} vs {1, 2} -> 2 of 2
    assert st["overlap"].tolist() == [0.5, 1.0]
    expected = -torch.log_softmax(logits, -1)[torch.arange(2), true]
    torch.testing.assert_close(st["ce"], expected)


def test_a_uniform_head_costs_log_k():
    st = ranking_stats(torch.zeros(3, 64), torch.rand(3, 64), torch.tensor([0, 5, 63]))
    assert st["ce"].tolist() == pytest.approx([math.log(64)] * 3)


def test_split_stats_finds_each_samples_futures_and_true_anchor():
    """The plumbing on a real generated agent: its futures come from the generator by scenario id, in the
    sample's own frame, and its true anchor is the intention point at its true endpoint."""
    from types import SimpleNamespace

    from data_prep.synthetic import scene_futures
    from studies.score_head import split_stats
    from unitraj_awta.geometry import to_agent_frame

    track, fut = next(iter(scene_futures(0, 3).items()))
    T = fut.xy.shape[1]
    origin = np.array([fut.xy[0, 0, 0] - 3.0, fut.xy[0, 0, 1] + 1.0, 0.7])  # some agent frame, not the world's
    alts = to_agent_frame(fut.xy, origin)
    J = len(alts)
    anchors = np.concatenate([alts[:, -1], [[500.0, 500.0], [-500.0, 500.0]]])  # one per future + 2 far
    true = torch.tensor([0, J - 1])  # two samples whose true futures are the first and the last possible one
    target = torch.zeros(2, T, 4)
    target[:, :, 0:2] = torch.from_numpy(alts[true.numpy()]).float()
    batch = SimpleNamespace(scenario_id=["synthetic-0-3"] * 2, track_id=[track] * 2,
                            origin=torch.tensor(np.stack([origin, origin])), target=target,
                            target_final_idx=torch.full((2,), T - 1))

    def model(batch):  # a head certain of each sample's true future
        logits = torch.full((2, J + 2), -20.0)
        logits[torch.arange(2), true] = 20.0
        return SimpleNamespace(logits=logits, anchors=torch.tensor(anchors, dtype=torch.float32))

    st, K = split_stats(SimpleNamespace(model=model), [batch])
    assert K == J + 2 and st["head_top1"] == 1.0 and st["ce"] < 1e-6
    # the Bayes ranking is the generator's own probabilities, one future per anchor
    p = fut.prob
    expected_top1 = np.mean([np.argmax(p) == 0, np.argmax(p) == J - 1])
    assert st["bayes_top1"] == pytest.approx(expected_top1)
    top6 = np.argsort(-p, kind="stable")[:6]
    assert st["bayes_topk"] == pytest.approx(np.mean([0 in top6, J - 1 in top6]))
