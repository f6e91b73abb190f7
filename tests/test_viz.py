"""Plots: what a sample plot draws, and the training-curve figure."""

import numpy as np
import torch
from matplotlib.figure import Figure

from unitraj_awta.data.batch import random_batch
from unitraj_awta.viz import plot_sample, save_sample_plots, training_curves_figure


def test_sample_plot_draws_map_agents_gt_and_hypotheses_by_score(tmp_path):
    batch = random_batch(batch_size=2, num_agents=4, num_polylines=5, future_len=12, seed=3)
    trajs = torch.randn(2, 6, 12, 2).cumsum(2)
    probs = torch.tensor([[0.05, 0.5, 0.1, 0.15, 0.1, 0.1]] * 2)
    ax = Figure().add_subplot(1, 1, 1)
    plot_sample(ax, batch, 1, trajs, probs)
    lines = ax.get_lines()
    hyps = [ln for ln in lines if ln.get_xydata().shape == (12, 2)
            and any(np.allclose(ln.get_xydata(), trajs[1, k].numpy()) for k in range(6))]
    assert len(hyps) == 6
    widths = {int(np.argmax([np.allclose(h.get_xydata(), trajs[1, k].numpy()) for k in range(6)])): h.get_linewidth()
              for h in hyps}
    assert max(widths, key=widths.get) == 1 and min(widths, key=widths.get) == 0  # shaded by score
    gt = batch.target[1, batch.target_mask[1], 0:2].numpy()
    assert any(ln.get_xydata().shape == gt.shape and np.allclose(ln.get_xydata(), gt) for ln in lines)
    polylines = int((batch.map_mask[1].sum(-1) > 1).sum())
    context = int(batch.agent_mask[1, 1:].any(-1).sum())
    assert len(lines) == polylines + context + 1 + 6 + 1  # map, context agents, history, hypotheses, GT
    paths = save_sample_plots(batch, trajs, probs, tmp_path, "s")
    assert [p.name for p in paths] == ["s_000.png", "s_001.png"] and all(p.stat().st_size > 1000 for p in paths)


def test_training_curves_have_metrics_and_log_temperature():
    rows = [{"epoch": e, "minADE6": 3.0 - 0.1 * e, "minFDE6": 6.0 - 0.2 * e, "temperature": 10 * 0.834**e}
            for e in range(5)]
    fig = training_curves_figure(rows)
    ax, ax2 = fig.axes
    assert [ln.get_label() for ln in ax.get_lines()] == ["minADE6", "minFDE6"]
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), [r["minFDE6"] for r in rows])
    assert ax2.get_yscale() == "log"
    np.testing.assert_allclose(ax2.get_lines()[0].get_ydata(), [r["temperature"] for r in rows])
    assert len(training_curves_figure([{**r, "temperature": float("nan")} for r in rows]).axes) == 1
