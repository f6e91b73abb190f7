"""One training step (forward + backward) at batch 32 on CPU for every model config, and the initial spread.

    .venv/bin/python -m benchmarks.bench_models [--configs wayformer mtr ...] [--repeats N] [--bf16] [--no-step]

Each config runs in a fresh subprocess so its peak RSS is its own. Reported per config: parameters,
step time (min over repeats after one warm-up step), peak RSS of the process, FLOPs of the step
(`torch.utils.flop_counter`), achieved FLOP/s and its fraction of this machine's fp32 matmul peak,
measured in the same run; and the initial spread of the 6 hypotheses (`mode_spread`, the mean over
seeds 0-2 of freshly built models in eval mode) on the real samples of ../shared/data (AV2 and
nuScenes-mini, through the pipeline at the model family's sample sizes; `UNITRAJ_SHARED_DATA` overrides
the folder). `--no-step` measures parameters and spread only. Writes benchmarks/results/models.json and
prints a markdown table.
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

from unitraj_awta.machine import cpu_kernels, cpu_name

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "models.json"
DATA = {"agent_feat_dim": 39, "map_feat_dim": 29, "future_len": 60, "past_len": 21}
# batch sizes of the protocol (docs/method.md §8): agents N, polylines M, points per polyline P
SIZES = {"wayformer": (32, 384, 30), "wayformer_polyline": (32, 384, 30), "mtr": (64, 768, 20),
         "mtr_nms": (64, 768, 20), "wayformer_tiny": (32, 128, 20), "wayformer_polyline_tiny": (32, 128, 20),
         "mtr_tiny": (32, 128, 20)}
SHARED = Path(os.environ.get("UNITRAJ_SHARED_DATA", ROOT.parent / "shared" / "data"))
SPREAD_SEEDS = (0, 1, 2)
BATCH = 32
ANCHORS = "UniTraj on this machine: Wayformer 17.8 s and 9.6 GB for this step; MTR cannot run on CPU."


def matmul_peak(dtype_name: str = "float32", n: int = 2048, repeats: int = 5, clock=time.perf_counter) -> float:
    """Best achieved FLOP per second of `clock` (wall by default; time.process_time: per CPU-second) of an
    n x n matmul."""
    import torch

    dtype = getattr(torch, dtype_name)
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        t = clock()
        a @ b
        best = min(best, clock() - t)
    return 2 * n ** 3 / best


def mode_spread(trajs) -> float:
    """Mean over samples of the mean endpoint distance between two different hypotheses (m).

    trajs: [B, K, T, >=2] -> sum_{i != j} ||end_i - end_j|| / (K (K - 1)), averaged over B.
    """
    import torch

    end = trajs[:, :, -1, :2].double()
    K = end.shape[1]
    return float((torch.cdist(end, end).sum((1, 2)) / (K * (K - 1))).mean())


def real_samples(shared: Path, preset: str, workdir: Path) -> dict:
    """{"av2": Batch, "nuscenes": Batch}: the AV2 scenario's samples and every other nuScenes-mini sample,
    built by the pipeline (UniTraj window) at the sample sizes of `preset` ("wayformer" | "mtr") in workdir."""
    from data_prep.av2 import Av2Source
    from data_prep.pipeline import run_pipeline
    from data_prep.presets import sample_config
    from data_prep.scenarionet import ScenarioNetSource
    from unitraj_awta.data.dataset import SampleDataset, collate_samples

    cfg = sample_config(preset, source="av2")  # the UniTraj window
    out = {}
    for name, source, step in (("av2", Av2Source(shared / "av2"), 1),
                               ("nuscenes", ScenarioNetSource(shared / "scenarionet" / "nuscenes_mini"), 2)):
        cache = Path(workdir) / f"{preset}_{name}"
        run_pipeline(source, cache, cfg, progress=False)
        ds = SampleDataset(str(cache))
        out[name] = collate_samples([ds[i] for i in range(0, len(ds), step)])
    return out


def initial_spread(name: str) -> dict:
    """Spread of the 6 selected hypotheses at init on the real samples, per input: mean over SPREAD_SEEDS."""
    import tempfile

    import torch

    preset = "wayformer" if name.startswith("wayformer") else "mtr"
    with tempfile.TemporaryDirectory() as tmp:
        batches = real_samples(SHARED, preset, Path(tmp))
    out = {}
    for source, batch in batches.items():
        per_seed = []
        for seed in SPREAD_SEEDS:
            model = build_model(name, seed).eval()
            with torch.no_grad():
                per_seed.append(mode_spread(model.select_modes(model(batch), 6).trajs))
        out[source] = {"samples": batch.batch_size, "per_seed": per_seed, "mean": sum(per_seed) / len(per_seed)}
    return out


def build_model(name: str, seed: int = 0):
    import numpy as np
    import torch
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from unitraj_awta.config_resolvers import register_resolvers
    from unitraj_awta.optim import network_config

    register_resolvers()
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):  # data=synthetic: the sizes of DATA
        cfg = compose("train", [f"model={name}", "run_dir=/tmp/unused", "run_name=x"])
    if "intention_points" in cfg.model and cfg.model.intention_points is None:  # mtr_nms: 64 points per type from random endpoints
        from unitraj_awta.models.intention_points import compute_intention_points

        rng = np.random.default_rng(0)
        ends = rng.normal(size=(2000, 2)) * [40.0, 10.0] + [30.0, 0.0]
        pts = compute_intention_points(ends, np.ones(2000, int), cfg.model.num_queries, seed=0, n_init=1)
        cfg.model.intention_points = pts["VEHICLE"].tolist()
    torch.manual_seed(seed)
    return instantiate(network_config(cfg.model))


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


def child(name: str, repeats: int, bf16: bool, step_too: bool = True) -> dict:
    """Runs in the subprocess: build, warm up, time, count FLOPs; then the initial spread."""
    import contextlib

    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from unitraj_awta.data.batch import random_batch
    from unitraj_awta.losses import AnnealedWTA, MultiHypothesisLoss, Progress
    from unitraj_awta.module import loss_inputs

    model = build_model(name).train()
    N, M, P = SIZES[name]
    params = sum(p.numel() for p in model.parameters())
    if not step_too:
        return {"config": name, "bf16_autocast": bf16, "params": params, "batch": BATCH, "agents": N,
                "polylines": M, "points": P, "step_s": None, "spread": initial_spread(name),
                "threads": torch.get_num_threads()}
    batch = random_batch(BATCH, N, M, P, past_len=DATA["past_len"], future_len=DATA["future_len"], seed=0)
    loss_fn = MultiHypothesisLoss(AnnealedWTA())
    progress = Progress(0, 0)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    def step():
        ctx = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
        with ctx:
            pred = model(batch)
            loss, _ = loss_fn(**loss_inputs(pred, batch), progress=progress)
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
    spread = None if bf16 else initial_spread(name)  # init does not depend on the step's dtype
    return {"config": name, "bf16_autocast": bf16, "params": params, "spread": spread,
            "batch": BATCH, "agents": N, "polylines": M, "points": P, "step_s": min(times),
            "step_s_median": sorted(times)[len(times) // 2], "step_cpu_s": cpu[times.index(min(times))],
            "repeats": repeats, "peak_rss_bytes": peak,
            "rss_before_step_bytes": rss_before, "flops": counter.get_total_flops(),
            "threads": torch.get_num_threads()}




def _spread_cell(r: dict) -> str:
    s = r.get("spread")
    return "–" if not s else f"{s['av2']['mean']:.3g} / {s['nuscenes']['mean']:.3g}"


def table(rows: list[dict], peak: float) -> str:
    head = ("| config | params | initial spread (m), AV2 / nuScenes | batch (N x M x P) | dtype | step (s) "
            "| CPU time (s) | peak RSS (GB) | GFLOP / step | GFLOP/s | % of fp32 matmul peak |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        first = (f"| {r['config']} | {r['params']:,} | {_spread_cell(r)} | {r['batch']} ({r['agents']} x "
                 f"{r['polylines']} x {r['points']}) | {'bf16 autocast' if r['bf16_autocast'] else 'fp32'} ")
        if r["step_s"] is None:
            lines.append(first + "| – | – | – | – | – | – |")
            continue
        rate = r["flops"] / r["step_s"]
        lines.append(first + f"| {r['step_s']:.2f} | {r['step_cpu_s']:.2f} | {r['peak_rss_bytes'] / 1e9:.2f} "
                     f"| {r['flops'] / 1e9:.0f} | {rate / 1e9:.0f} | {100 * rate / peak:.0f} % |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--configs", nargs="+", default=list(SIZES), choices=list(SIZES))
    p.add_argument("--repeats", type=int, default=None, help="timed steps (default 3 paper size, 10 tiny)")
    p.add_argument("--bf16", action="store_true", help="also run each config under bf16 autocast")
    p.add_argument("--no-step", action="store_true", help="parameters and initial spread only (no step timing)")
    p.add_argument("--output", default=str(RESULTS))
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--child-bf16", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.repeats, args.child_bf16, not args.no_step)))
        return 0

    load_start = os.getloadavg()
    peak = matmul_peak("float32")
    peak_bf16 = matmul_peak("bfloat16")
    rows = []
    for name in args.configs:
        for bf16 in (False, True) if args.bf16 and not args.no_step else (False,):
            repeats = args.repeats or (10 if name.endswith("_tiny") else 3)
            cmd = [sys.executable, "-m", "benchmarks.bench_models", "--child", name, "--repeats", str(repeats)]
            if bf16:
                cmd.append("--child-bf16")
            if args.no_step:
                cmd.append("--no-step")
            out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=dict(os.environ))
            if out.returncode:
                print(out.stderr, file=sys.stderr)
                raise SystemExit(f"{name}: benchmark child failed")
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"{name}{' bf16' if bf16 else ''}: step {rows[-1]['step_s']} s, spread "
                  f"{_spread_cell(rows[-1])} m", file=sys.stderr)
    peak = max(peak, matmul_peak("float32"))  # again at the end: the machine is shared
    result = {"date": time.strftime("%Y-%m-%d"), "cpu": cpu_name(), "kernels": cpu_kernels(), "cores": os.cpu_count(),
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
