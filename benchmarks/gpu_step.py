"""The bf16 training step of the paper-size models on one GPU, and the objective on the GPU (`make bench-gpu`).

    .venv/bin/python -m benchmarks.gpu_step [--configs mtr wayformer] [--batch 32] [--steps 20]
    .venv/bin/python -m benchmarks.gpu_step --smoke          # tiny configs, a few steps, runs on the CPU too

Per config: one training step = forward under bf16 autocast (``trainer=gpu`` trains bf16-mixed), the
aWTA objective, backward and an AdamW step, on random batches at the protocol's sizes (docs/method.md §8, as
`bench_models`). Reported: samples/s/GPU (median step time after warm-up steps, the device synchronised
around each step) and peak memory (``torch.cuda.max_memory_allocated``; the process's peak RSS on a
CPU). The anchor is the paper's throughput for MTR on AV2, about 750 samples/s per GPU on 8 x A100
(256 samples per step over 8 GPUs); a different GPU model or data loading are not accounted for, so the
ratio is indicative.

The objective: `benchmarks.bench_losses`' cases (ours, the official aWTA structure and the official WTA
path, same inputs, alternating) moved to the device, timed with the device synchronised.

Writes benchmarks/results/gpu.json (``--smoke`` writes only where ``--out`` says: a smoke run is not a
measurement) and prints markdown tables.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import statistics
import sys
import time
from pathlib import Path

import torch

from benchmarks import bench_losses
from benchmarks.bench_models import DATA, SIZES, build_model
from unitraj_awta.atomic_io import write_json_atomic
from unitraj_awta.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "gpu.json"
PAPER_MTR_SAMPLES_PER_S_PER_GPU = 750.0  # MTR on AV2, 8 x A100, the aWTA paper's setting
PAPER_ANCHOR = "paper: MTR on AV2 ~750 samples/s/GPU (8 x A100, batch 256 = 32 per GPU)"


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _peak_memory(device: torch.device) -> int:
    if device.type == "cuda":
        return int(torch.cuda.max_memory_allocated(device))
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def training_step(name: str, device: torch.device, batch_size: int, steps: int, warmup: int,
                  bf16: bool = True, sizes: tuple[int, int, int] | None = None) -> dict:
    """Time `steps` training steps of model config `name` (after `warmup` steps) on `device`."""
    from unitraj_awta.data.batch import random_batch
    from unitraj_awta.losses import AnnealedWTA, MultiHypothesisLoss, Progress
    from unitraj_awta.module import loss_inputs

    model = build_model(name).to(device).train()
    N, M, P = sizes or SIZES[name]
    batch = random_batch(batch_size, N, M, P, past_len=DATA["past_len"], future_len=DATA["future_len"],
                         seed=0).to(device)
    loss_fn = MultiHypothesisLoss(AnnealedWTA())
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    progress = Progress(0, 0)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)

    def step() -> float:
        ctx = torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
        with ctx:
            pred = model(batch)
            loss, _ = loss_fn(**loss_inputs(pred, batch), progress=progress)
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        return float(loss.detach())

    for _ in range(warmup):
        step()
    times, losses = [], []
    for _ in range(steps):
        _sync(device)
        t0 = time.perf_counter()
        losses.append(step())
        _sync(device)
        times.append(time.perf_counter() - t0)
    step_s = statistics.median(times)
    row = {"config": name, "device": str(device), "bf16_autocast": bf16, "batch": batch_size, "agents": N,
           "polylines": M, "points": P, "params": sum(p.numel() for p in model.parameters()),
           "step_s": step_s, "step_s_min": min(times), "steps": steps, "warmup": warmup,
           "samples_per_s": batch_size / step_s, "peak_memory_bytes": _peak_memory(device),
           "finite_loss": all(map(lambda v: v == v and abs(v) != float("inf"), losses))}
    if name == "mtr":
        row["vs_paper_mtr"] = row["samples_per_s"] / PAPER_MTR_SAMPLES_PER_S_PER_GPU
    return row


def objective(device: torch.device, cases: list[str], modes: list[int], repeats: int) -> list[dict]:
    """`bench_losses`' cases on `device`: ours, the official aWTA and the official WTA path (wall ms,
    the device synchronised around each forward + backward)."""
    from unitraj_awta.losses import AnnealedWTA, MultiHypothesisLoss
    from unitraj_awta.models.prediction import Prediction
    from unitraj_awta.module import loss_inputs

    rows = []
    for case in cases:
        for K in modes:
            pred_cpu, batch_cpu, _ = bench_losses.make_inputs(case, K)
            moved = {}

            def mv(t, moved=moved):
                if t is None:
                    return None
                if id(t) not in moved:
                    moved[id(t)] = t.detach().to(device).requires_grad_()
                return moved[id(t)]

            pred = Prediction(trajs=mv(pred_cpu.trajs), logits=mv(pred_cpu.logits),
                              layer_trajs=[mv(t) for t in pred_cpu.layer_trajs] if pred_cpu.layer_trajs else None,
                              layer_logits=[mv(t) for t in pred_cpu.layer_logits] if pred_cpu.layer_logits else None,
                              dense_future=mv(pred_cpu.dense_future))
            leaves = list(moved.values())
            batch = batch_cpu.to(device)
            mtr = case == "mtr"
            ours = MultiHypothesisLoss(AnnealedWTA(T0=10.0, rho=0.834), vel_weight=0.5,
                                       cls_reduction="sum" if mtr else "mean", dense_weight=1.0 if mtr else 0.0)
            temperature = ours.weighting.schedule_values(bench_losses.PROGRESS, K)["temperature"]
            official = bench_losses.official_mtr if mtr else bench_losses.official_wayformer
            fns = {"ours": lambda: ours(**loss_inputs(pred, batch), progress=bench_losses.PROGRESS)[0],  # noqa: B023
                   "official_awta": lambda: official(pred, batch, temperature, awta=True),  # noqa: B023
                   "official_wta": lambda: official(pred, batch, temperature, awta=False)}  # noqa: B023
            times: dict[str, list[float]] = {k: [] for k in fns}
            last = {}
            for i in range(repeats + 2):
                for name, fn in fns.items():
                    for leaf in leaves:
                        leaf.grad = None
                    _sync(device)
                    t0 = time.perf_counter()
                    loss = fn()
                    loss.backward()
                    _sync(device)
                    if i >= 2:
                        times[name].append(1e3 * (time.perf_counter() - t0))
                    last[name] = (loss.detach(), [leaf.grad.clone() for leaf in leaves])
            ms = {k: statistics.median(v) for k, v in times.items()}
            rows.append({"case": case, "K": K, "B": batch.batch_size, "device": str(device),
                         **{f"{k}_ms": v for k, v in ms.items()},
                         "speedup_vs_official_awta": ms["official_awta"] / ms["ours"],
                         "ours_over_official_wta": ms["ours"] / ms["official_wta"],
                         "rel_diff_loss": bench_losses.rel(last["ours"][0], last["official_awta"][0]),
                         "rel_diff_grad": max(bench_losses.rel(a, b) for a, b in
                                              zip(last["ours"][1], last["official_awta"][1]))})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", nargs="+", default=["mtr", "wayformer"], choices=list(SIZES))
    ap.add_argument("--batch", type=int, default=32, help="samples per GPU (the paper's MTR: 256 / 8 = 32)")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=11, help="objective: timed rounds")
    ap.add_argument("--device", default=None, help="default: cuda when available, else cpu")
    ap.add_argument("--fp32", action="store_true", help="no bf16 autocast")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny configs and sizes, 2 steps, objective at K = 6 only: checks the script, measures nothing")
    ap.add_argument("--out", default=None, help=f"result file (default {RESULTS.relative_to(ROOT)}; none with --smoke)")
    args = ap.parse_args(argv)
    device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    if device.type == "cpu" and not args.smoke:
        print("gpu_step: no GPU here; nothing measured (use --smoke to check the script on the CPU)", file=sys.stderr)
        return 2
    if args.smoke:
        configs = [f"{c}_tiny" if f"{c}_tiny" in SIZES else c for c in args.configs]
        steps = [training_step(c, device, batch_size=4, steps=2, warmup=1, bf16=not args.fp32, sizes=(8, 16, 10))
                 for c in configs]
        obj = objective(device, ["wayformer", "mtr"], [6], repeats=1)
    else:
        steps = [training_step(c, device, args.batch, args.steps, args.warmup, bf16=not args.fp32)
                 for c in args.configs]
        obj = objective(device, ["wayformer", "mtr"], [6, 64], args.repeats)
    gpu = torch.cuda.get_device_name(device) if device.type == "cuda" else cpu_name()
    meta = {"command": "python -m benchmarks.gpu_step" + (" --smoke" if args.smoke else ""), "smoke": args.smoke,
            "date": time.strftime("%Y-%m-%d"), "machine": gpu, "torch": torch.__version__,
            "cuda": torch.version.cuda, "anchor": PAPER_ANCHOR, "host_cpus": os.cpu_count()}
    doc = {"meta": meta, "rows": steps, "objective": obj}
    out = args.out or (None if args.smoke else str(RESULTS))
    if out:
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, doc)
    print(f"{gpu}, torch {torch.__version__}{' (smoke run: not a measurement)' if args.smoke else ''}\n")
    print("| config | batch | dtype | step ms | samples/s/GPU | peak memory (GB) | vs paper MTR (750/s) |")
    print("|---|---|---|---|---|---|---|")
    for r in steps:
        vs = f"{r['vs_paper_mtr']:.2f}x" if "vs_paper_mtr" in r else "-"
        print(f"| {r['config']} | {r['batch']} | {'bf16 autocast' if r['bf16_autocast'] else 'fp32'} "
              f"| {1e3 * r['step_s']:.1f} | {r['samples_per_s']:.0f} | {r['peak_memory_bytes'] / 1e9:.2f} | {vs} |")
    print("\n| objective | K | ours ms | official aWTA ms | official WTA path ms | vs official aWTA | ours / WTA path |")
    print("|---|---|---|---|---|---|---|")
    for r in obj:
        print(f"| {r['case']} | {r['K']} | {r['ours_ms']:.2f} | {r['official_awta_ms']:.2f} "
              f"| {r['official_wta_ms']:.2f} | {r['speedup_vs_official_awta']:.1f}x | {r['ours_over_official_wta']:.2f} |")
    if out:
        print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
