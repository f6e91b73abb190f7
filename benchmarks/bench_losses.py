"""Forward + backward of the aWTA objective: batched over K (ours) vs a per-mode loop (the official structure).

    .venv/bin/python -m benchmarks.bench_losses [--repeats 7] [--batch 256]

Prints a markdown table and writes benchmarks/results/losses.json. Both versions compute the same
objective (ADE assignment, softmin weights, GMM NLL [+ velocity L1] weighted by q, CE on the winner,
layers averaged); the table shows their largest relative difference in value and gradient.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from benchmarks.machine import cpu_name as cpu_model
from unitraj_awta.data.batch import random_batch
from unitraj_awta.losses import MultiHypothesisLoss, Progress
from unitraj_awta.models.prediction import Prediction

PROGRESS = Progress(epoch=5, step=0, max_epochs=150)
RESULTS = Path(__file__).resolve().parent / "results" / "losses.json"


def _mode_nll(traj: torch.Tensor, gt: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """GMM NLL of one mode through plain autograd, as the official per-mode loop writes it.

    traj [B, T, C], gt [B, T, 2], m [B, T] float -> [B] summed over valid steps.
    """
    dx = gt[:, :, 0] - traj[:, :, 0]
    dy = gt[:, :, 1] - traj[:, :, 1]
    log_std1 = torch.clip(traj[:, :, 2], min=-1.609, max=5.0)
    log_std2 = torch.clip(traj[:, :, 3], min=-1.609, max=5.0)
    std1, std2 = torch.exp(log_std1), torch.exp(log_std2)
    rho = torch.clip(traj[:, :, 4], min=-0.5, max=0.5)
    coef = log_std1 + log_std2 + 0.5 * torch.log(1 - rho**2)
    expo = (0.5 / (1 - rho**2)) * (dx**2 / std1**2 + dy**2 / std2**2 - 2 * rho * dx * dy / (std1 * std2))
    return ((coef + expo) * m).sum(dim=-1)


def loop_objective(pred: Prediction, batch, temperature: float, vel_weight: float = 0.5) -> torch.Tensor:
    """The same objective with the official code's structure: plain autograd, one mode (and layer) at a time."""
    y, m = batch.target, batch.target_mask.float()
    gt = y[..., :2]
    layers = pred.layer_trajs or [pred.trajs]
    logits_l = pred.layer_logits or [pred.logits]
    last = layers[-1]
    # assignment from the last layer: mean L2 over valid steps, detached
    dist = (last[..., 0:2].detach() - gt[:, None]).norm(dim=-1)
    dist = (dist * m[:, None]).sum(-1) / m.sum(-1)[:, None]
    q = torch.softmax(-(dist - dist.min(-1, keepdim=True).values) / temperature, dim=-1).detach()
    winner = dist.argmin(-1)
    total = 0.0
    for trajs, logits in zip(layers, logits_l):
        reg = 0.0
        vel = 0.0
        for k in range(trajs.shape[1]):  # slicing one mode costs a full-size zero gradient in backward
            traj = trajs[:, k]
            reg = reg + _mode_nll(traj, gt, m) * q[:, k]
            if traj.shape[-1] == 7:
                vel = vel + ((traj[:, :, 5:7] - y[:, :, 2:4]).abs().sum(-1) * m).sum(-1) * q[:, k]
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


def time_pair(fns: dict, leaves: list[torch.Tensor], repeats: int) -> dict:
    """Run the candidates alternately (so load on a shared machine hits both alike) and time each.

    Returns per name: median wall ms, median CPU ms of this thread, and the loss and gradients of its
    last run. CPU time of the thread is the robust number on a shared machine with one intra-op thread.
    """
    out = {name: {"wall": [], "cpu": []} for name in fns}
    for i in range(repeats + 2):  # 2 warm-up rounds
        for name, fn in fns.items():
            for leaf in leaves:
                leaf.grad = None
            w0, c0 = time.perf_counter(), time.thread_time()
            loss = fn()
            loss.backward()
            w1, c1 = time.perf_counter(), time.thread_time()
            if i >= 2:
                out[name]["wall"].append(1e3 * (w1 - w0))
                out[name]["cpu"].append(1e3 * (c1 - c0))
            out[name]["loss"] = loss.detach()
            out[name]["grads"] = [leaf.grad.clone() for leaf in leaves]
    for r in out.values():
        r["wall_ms"], r["cpu_ms"] = statistics.median(r.pop("wall")), statistics.median(r.pop("cpu"))
    return out


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max().clamp(min=1e-30))




def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--horizon", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--threads", type=int, default=1,
                    help="intra-op threads (default 1: with 2 threads on a shared 2-core machine, OpenMP "
                         "barriers make timings swing by 10x)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cases = [("wayformer-style (C=5, 1 layer)", 5, 1), ("mtr-style (C=7, 6 layers, use_last)", 7, 6)]
    rows = []
    for name, C, layers in cases:
        for K in (6, 64):
            pred, batch, leaves = make_inputs(args.batch, K, args.horizon, C, layers)
            loss_fn = MultiHypothesisLoss(method="awta", T0=10.0, rho=0.834, dense_weight=0.0)
            temperature = loss_fn.schedule_values(PROGRESS, K)["temperature"]
            res = time_pair({
                "vectorised": lambda: loss_fn(pred, batch, PROGRESS)[0],  # noqa: B023
                "loop": lambda: loop_objective(pred, batch, temperature),  # noqa: B023
            }, leaves, args.repeats)
            v, lp = res["vectorised"], res["loop"]
            rows.append({
                "case": name, "B": args.batch, "T": args.horizon, "K": K, "C": C, "layers": layers,
                "vectorised_cpu_ms": v["cpu_ms"], "loop_cpu_ms": lp["cpu_ms"],
                "vectorised_wall_ms": v["wall_ms"], "loop_wall_ms": lp["wall_ms"],
                "speedup_cpu": lp["cpu_ms"] / v["cpu_ms"], "speedup_wall": lp["wall_ms"] / v["wall_ms"],
                "rel_diff_loss": rel(v["loss"], lp["loss"]),
                "rel_diff_grad": max(rel(a, b) for a, b in zip(v["grads"], lp["grads"])),
            })
    meta = {"command": "python -m benchmarks.bench_losses", "date": time.strftime("%Y-%m-%d"), "cpu": cpu_model(), "logical_cpus": os.cpu_count(),
            "threads": torch.get_num_threads(), "torch": torch.__version__, "repeats": args.repeats,
            "statistic": "median over alternating runs of forward+backward; cpu = this thread's CPU time"}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    print(f"CPU: {meta['cpu']} ({meta['logical_cpus']} cores), {meta['threads']} intra-op thread(s), "
          f"torch {meta['torch']}, median of {args.repeats} alternating runs\n")
    print("| case | B | T | K | vectorised ms (CPU / wall) | per-mode loop ms (CPU / wall) "
          "| speed-up (CPU / wall) | max rel. diff loss / grad |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['B']} | {r['T']} | {r['K']} "
              f"| {r['vectorised_cpu_ms']:.1f} / {r['vectorised_wall_ms']:.1f} "
              f"| {r['loop_cpu_ms']:.1f} / {r['loop_wall_ms']:.1f} "
              f"| {r['speedup_cpu']:.1f}x / {r['speedup_wall']:.1f}x "
              f"| {r['rel_diff_loss']:.1e} / {r['rel_diff_grad']:.1e} |")
    print(f"\nwrote {RESULTS}")


if __name__ == "__main__":
    main()
