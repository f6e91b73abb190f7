"""One training step (forward + backward) at batch 32 on CPU for every model config.

    .venv/bin/python -m benchmarks.bench_models [--configs wayformer mtr ...] [--repeats N] [--bf16]

Each config runs in a fresh subprocess so its peak RSS is its own. Reported per config: parameters,
step time (min over repeats after one warm-up step), peak RSS of the process, FLOPs of the step
(`torch.utils.flop_counter`), achieved FLOP/s and its fraction of this machine's fp32 matmul peak,
measured in the same run. Writes benchmarks/results/models.json and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from benchmarks.machine import cpu_name as cpu_model

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "models.json"
DATA = {"agent_feat_dim": 39, "map_feat_dim": 29, "future_len": 60, "past_len": 21}
# batch sizes of the protocol (SPEC §8): agents N, polylines M, points per polyline P
SIZES = {"wayformer": (32, 384, 30), "mtr": (64, 768, 20), "mtr_nms": (64, 768, 20),
         "wayformer_tiny": (32, 128, 20), "mtr_tiny": (32, 128, 20)}
BATCH = 32
ANCHORS = "UniTraj on this machine: Wayformer 17.8 s and 9.6 GB for this step; MTR cannot run on CPU."


def matmul_peak(dtype_name: str = "float32", n: int = 2048, repeats: int = 5) -> float:
    """Best achieved FLOP/s of an n x n matmul."""
    import torch

    dtype = getattr(torch, dtype_name)
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n ** 3 / best


def build_model(name: str):
    import numpy as np
    import torch
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = OmegaConf.merge({"data": DATA}, {"model": OmegaConf.load(ROOT / "conf" / "model" / f"{name}.yaml")})
    if "intention_points" in cfg.model and cfg.model.intention_points is None:  # mtr_nms: 64 points per type from random endpoints
        from unitraj_awta.models.intention_points import compute_intention_points

        rng = np.random.default_rng(0)
        ends = rng.normal(size=(2000, 2)) * [40.0, 10.0] + [30.0, 0.0]
        pts = compute_intention_points(ends, np.ones(2000, int), cfg.model.num_queries, seed=0, n_init=1)
        cfg.model.intention_points = pts["VEHICLE"].tolist()
    torch.manual_seed(0)
    return instantiate(cfg.model)


def cpu_attention_flops() -> dict:
    """FLOP formulas for the CPU fused attention kernels, which `FlopCounterMode` does not count (torch
    2.13). Masked (local) attention is counted dense: that is the work the kernel does."""
    import torch
    from torch.utils.flop_counter import sdpa_backward_flop_count, sdpa_flop_count

    aten = torch.ops.aten

    def fwd(q, k, v, *args, out_shape=None, **kwargs):
        return sdpa_flop_count(q, k, v)

    def bwd(grad_out, q, k, v, *args, out_shape=None, **kwargs):
        return sdpa_backward_flop_count(grad_out, q, k, v)

    return {aten._scaled_dot_product_flash_attention_for_cpu: fwd,
            aten._scaled_dot_product_flash_attention_for_cpu_backward: bwd}


def child(name: str, repeats: int, bf16: bool) -> dict:
    """Runs in the subprocess: build, warm up, time, count FLOPs."""
    import contextlib

    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from unitraj_awta.data.batch import random_batch
    from unitraj_awta.losses import MultiHypothesisLoss, Progress

    model = build_model(name).train()
    N, M, P = SIZES[name]
    batch = random_batch(BATCH, N, M, P, past_len=DATA["past_len"], future_len=DATA["future_len"], seed=0)
    loss_fn = MultiHypothesisLoss("awta")
    progress = Progress(0, 0)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    def step():
        ctx = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
        with ctx:
            pred = model(batch)
            loss, _ = loss_fn(pred, batch, progress)
        loss.backward()
        model.zero_grad(set_to_none=True)

    step()  # warm-up: allocator, oneDNN primitives
    times, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        step()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    with FlopCounterMode(display=False, custom_mapping=cpu_attention_flops()) as counter:
        step()
    return {"config": name, "bf16_autocast": bf16, "params": sum(p.numel() for p in model.parameters()),
            "batch": BATCH, "agents": N, "polylines": M, "points": P, "step_s": min(times),
            "step_s_median": sorted(times)[len(times) // 2], "step_cpu_s": cpu[times.index(min(times))],
            "repeats": repeats, "peak_rss_bytes": peak,
            "rss_before_step_bytes": rss_before, "flops": counter.get_total_flops(),
            "threads": torch.get_num_threads()}




def table(rows: list[dict], peak: float) -> str:
    head = ("| config | params | batch (N x M x P) | dtype | step (s) | CPU time (s) | peak RSS (GB) "
            "| GFLOP / step | GFLOP/s | % of fp32 matmul peak |\n|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        rate = r["flops"] / r["step_s"]
        lines.append(f"| {r['config']} | {r['params'] / 1e6:.2f} M | {r['batch']} ({r['agents']} x {r['polylines']} "
                     f"x {r['points']}) | {'bf16 autocast' if r['bf16_autocast'] else 'fp32'} | {r['step_s']:.2f} "
                     f"| {r['step_cpu_s']:.2f} "
                     f"| {r['peak_rss_bytes'] / 1e9:.2f} | {r['flops'] / 1e9:.0f} | {rate / 1e9:.0f} "
                     f"| {100 * rate / peak:.0f} % |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--configs", nargs="+", default=list(SIZES), choices=list(SIZES))
    p.add_argument("--repeats", type=int, default=None, help="timed steps (default 3 paper size, 10 tiny)")
    p.add_argument("--bf16", action="store_true", help="also run each config under bf16 autocast")
    p.add_argument("--output", default=str(RESULTS))
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--child-bf16", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.repeats, args.child_bf16)))
        return 0

    load_start = os.getloadavg()
    peak = matmul_peak("float32")
    peak_bf16 = matmul_peak("bfloat16")
    rows = []
    for name in args.configs:
        for bf16 in (False, True) if args.bf16 else (False,):
            repeats = args.repeats or (10 if name.endswith("_tiny") else 3)
            cmd = [sys.executable, "-m", "benchmarks.bench_models", "--child", name, "--repeats", str(repeats)]
            if bf16:
                cmd.append("--child-bf16")
            out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=dict(os.environ))
            if out.returncode:
                print(out.stderr, file=sys.stderr)
                raise SystemExit(f"{name}: benchmark child failed")
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"{name}{' bf16' if bf16 else ''}: {rows[-1]['step_s']:.2f} s", file=sys.stderr)
    peak = max(peak, matmul_peak("float32"))  # again at the end: the machine is shared
    result = {"date": time.strftime("%Y-%m-%d"), "cpu": cpu_model(), "cores": os.cpu_count(),
              "torch_threads": rows[0]["threads"] if rows else None, "matmul_peak_fp32_flops": peak,
              "matmul_peak_bf16_flops": peak_bf16, "load_average_start_end": [load_start[0], os.getloadavg()[0]],
              "anchor": ANCHORS, "rows": rows}
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(result, indent=2) + "\n")
    print(f"CPU: {result['cpu']}, {result['cores']} cores; fp32 matmul peak {peak / 1e9:.0f} GFLOP/s, "
          f"bf16 {peak_bf16 / 1e9:.0f} GFLOP/s; load average {load_start[0]:.1f} -> {os.getloadavg()[0]:.1f}\n")
    print(table(rows, peak))
    print(f"\n{ANCHORS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
