"""The loss benchmarks' anchors compute the same objective as ours (so the ratios compare equal work), and
the GPU script runs end to end in its CPU smoke mode."""

import json

import torch

from benchmarks import bench_losses, gpu_step
from unitraj_awta.losses import AnnealedWTA, MultiHypothesisLoss
from unitraj_awta.module import loss_inputs


def _grads(loss, leaves):
    return torch.autograd.grad(loss, leaves)


def test_official_structures_equal_ours():
    for case, K in (("wayformer", 6), ("mtr", 6)):
        pred, batch, leaves = bench_losses.make_inputs(case, K)
        mtr = case == "mtr"
        ours = MultiHypothesisLoss(AnnealedWTA(), vel_weight=0.5, cls_reduction="sum" if mtr else "mean",
                                   dense_weight=1.0 if mtr else 0.0)
        temperature = ours.weighting.schedule_values(bench_losses.PROGRESS, K)["temperature"]
        official = bench_losses.official_mtr if mtr else bench_losses.official_wayformer
        a = ours(**loss_inputs(pred, batch), progress=bench_losses.PROGRESS)[0]
        b = official(pred, batch, temperature, awta=True)
        assert bench_losses.rel(a.detach(), b.detach()) < 1e-6
        for ga, gb in zip(_grads(a, leaves), _grads(b, leaves)):
            assert bench_losses.rel(ga, gb) < 1e-5
        # the WTA path is another objective: it trains the nearest mode only
        w = official(pred, batch, temperature, awta=False)
        gw = _grads(w, leaves)[0]
        assert (gw.abs().sum(dim=(-1, -2)) > 0).sum(dim=-1).eq(1).all()  # one mode per sample has a gradient
    assert bench_losses.bytes_to_move(leaves, batch, True) > 2 * sum(t.numel() * 4 for t in leaves)


def test_gpu_step_smoke_runs_on_cpu(tmp_path):
    out = tmp_path / "gpu.json"
    assert gpu_step.main(["--smoke", "--configs", "wayformer", "--out", str(out), "--device", "cpu"]) == 0
    doc = json.loads(out.read_text())
    assert doc["meta"]["smoke"] is True
    (row,) = doc["rows"]
    assert row["config"] == "wayformer_tiny" and row["finite_loss"] and row["samples_per_s"] > 0
    assert {r["case"] for r in doc["objective"]} == {"wayformer", "mtr"}
    assert all(r["rel_diff_loss"] < 1e-5 for r in doc["objective"])
    # without a GPU, a real (non-smoke) run refuses instead of reporting CPU numbers as GPU ones
    if not torch.cuda.is_available():
        assert gpu_step.main(["--out", str(tmp_path / "no.json")]) == 2
        assert not (tmp_path / "no.json").exists()
