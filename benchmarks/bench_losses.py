"""Forward + backward of the aWTA objective: batched over K (ours) vs a per-mode loop (the official structure).

    .venv/bin/python -m benchmarks.bench_losses [--repeats 7] [--batch 256]

Prints a markdown table and writes benchmarks/results/losses.json. Both versions compute the same
objective (ADE assignment, softmin weights, GMM NLL [+ velocity L1] weighted by q, CE on the winner,
layers averaged); the table shows their largest relative difference in value and gradient.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from unitraj_awta.data.batch import random_batch
from unitraj_awta.losses import MultiHypothesisLoss, Progress, hypothesis_weights
from unitraj_awta.losses.regression import gaussian_nll, velocity_l1
from unitraj_awta.models.prediction import Prediction

PROGRESS = Progress(epoch=5, step=0, max_epochs=150)
RESULTS = Path(__file__).resolve().parent / "results" / "losses.json"


def loop_objective(pred: Prediction, batch, temperature: float, vel_weight: float = 0.5) -> torch.Tensor:
    """The same objective, one mode (and one layer) at a time, as the official code is structured."""
    y, mask = batch.target, batch.target_mask
    m = mask.float()
    layers = pred.layer_trajs or [pred.trajs]
    logits_l = pred.layer_logits or [pred.logits]
    last = layers[-1].detach()
    K = last.shape[1]
    cols = []
    for k in range(K):  # assignment distance, per mode
        err = torch.linalg.vector_norm(last[:, k, :, :2] - y[..., :2], dim=-1)
        cols.append((err * m).sum(-1) / m.sum(-1).clamp(min=1))
    dist = torch.stack(cols, dim=1)
    q = hypothesis_weights("awta", dist, temperature=temperature)
    winner = dist.argmin(-1)
    total = 0.0
    for trajs, logits in zip(layers, logits_l):
        reg = 0.0
        vel = 0.0
        for k in range(K):  # weighted regression, per mode: slicing costs a full-size gradient each in backward
            reg = reg + q[:, k] * gaussian_nll(trajs[:, k], y, mask)
            if trajs.shape[-1] == 7:
                vel = vel + q[:, k] * velocity_l1(trajs[:, k, :, 5:7], y[..., 2:4], mask)
        total = total + (reg + vel_weight * vel).mean() + F.cross_entropy(logits, winner)
    return total / len(layers)


def make_inputs(B: int, K: int, T: int, C: int, layers: int, seed: int = 0):
    batch = random_batch(batch_size=B, num_agents=2, num_polylines=2, num_points=2, future_len=T, seed=seed)
    g = torch.Generator().manual_seed(seed + 1)
    tl = [torch.randn(B, K, T, C, generator=g).mul_(3).requires_grad_() for _ in range(layers)]
    ll = [torch.randn(B, K, generator=g).requires_grad_() for _ in range(layers)]
    multi = layers > 1
    pred = Prediction(trajs=tl[-1], logits=ll[-1], layer_trajs=tl if multi else None,
                      layer_logits=ll if multi else None)
    return pred, batch, tl + ll


def time_fb(fn, leaves, repeats: int) -> tuple[float, torch.Tensor, list[torch.Tensor]]:
    """Median seconds of forward + backward; also the loss and gradients of the last run."""
    times = []
    for i in range(repeats + 2):  # 2 warm-up runs
        for leaf in leaves:
            leaf.grad = None
        t0 = time.perf_counter()
        loss = fn()
        loss.backward()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    return statistics.median(times), loss.detach(), [leaf.grad.clone() for leaf in leaves]


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max().clamp(min=1e-30))


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--horizon", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    torch.manual_seed(0)
    cases = [("wayformer-style (C=5, 1 layer)", 5, 1), ("mtr-style (C=7, 6 layers, use_last)", 7, 6)]
    rows = []
    for name, C, layers in cases:
        for K in (6, 64):
            pred, batch, leaves = make_inputs(args.batch, K, args.horizon, C, layers)
            loss_fn = MultiHypothesisLoss(method="awta", T0=10.0, rho=0.834, dense_weight=0.0)
            temperature = loss_fn.schedule_values(PROGRESS, K)["temperature"]
            t_vec, l_vec, g_vec = time_fb(lambda: loss_fn(pred, batch, PROGRESS)[0], leaves, args.repeats)  # noqa: B023
            t_loop, l_loop, g_loop = time_fb(lambda: loop_objective(pred, batch, temperature), leaves,  # noqa: B023
                                             args.repeats)
            rows.append({
                "case": name, "B": args.batch, "T": args.horizon, "K": K, "C": C, "layers": layers,
                "vectorised_ms": 1e3 * t_vec, "loop_ms": 1e3 * t_loop, "speedup": t_loop / t_vec,
                "rel_diff_loss": rel(l_vec, l_loop), "rel_diff_grad": max(rel(a, b) for a, b in zip(g_vec, g_loop)),
            })
    meta = {"command": "python -m benchmarks.bench_losses", "cpu": cpu_model(), "threads": torch.get_num_threads(),
            "torch": torch.__version__, "repeats": args.repeats, "statistic": "median of forward+backward"}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    print(f"CPU: {meta['cpu']}, {meta['threads']} threads, torch {meta['torch']}, median of {args.repeats}\n")
    print("| case | B | T | K | vectorised (ms) | per-mode loop (ms) | speed-up | rel. diff loss / grad |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['B']} | {r['T']} | {r['K']} | {r['vectorised_ms']:.1f} | {r['loop_ms']:.1f} "
              f"| {r['speedup']:.1f}x | {r['rel_diff_loss']:.1e} / {r['rel_diff_grad']:.1e} |")
    print(f"\nwrote {RESULTS}")


if __name__ == "__main__":
    main()
