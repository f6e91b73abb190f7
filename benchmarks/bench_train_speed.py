"""Training-step speed of the tiny models on synthetic batches from the real loader (issue 13 item 3).

One process, one run: the fp32 matmul peak of this machine (a 2048^3 matmul, FLOP per CPU-second), then
for each tiny model a full training step (loader batch -> forward -> aWTA loss -> backward -> AdamW step)
on the synthetic split at three map sizes (`SETTINGS`): 384 lane segments of 30 points 0.5 m apart (the
synthetic default when issue 13 was filed), the nearest 64 of them (the first change), and 64 segments of
6 points 2.5 m apart (today's `conf/data/sample/synthetic.yaml`). Reported: samples/s from CPU time (user
+ sys of this process, robust to other jobs on the machine) and from wall time, FLOPs per step
(`torch.utils.flop_counter`) and their rate against the matmul peak. These are data-size changes: the model
sees fewer map points. Their effect on what the model learns is measured separately (docs/method.md §7.11:
the default run ends at 7.6 m instead of 10.1 m over 3 seeds at the same steps).

    python -m benchmarks.bench_train_speed [--threads 1] [--steps 5] [--models wayformer_tiny mtr_tiny]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import tempfile
import time
from pathlib import Path

from benchmarks.bench_models import matmul_peak
from unitraj_awta.atomic_io import write_json_atomic
from unitraj_awta.machine import cpu_kernels, cpu_name

OUT = Path(__file__).parent / "results" / "bench_train_speed.json"
#: label -> (lane segments, points per segment, metres between points)
SETTINGS = {"384 x 30 points, 0.5 m (issue 13 filed)": (384, 30, 0.5), "64 x 30 points, 0.5 m": (64, 30, 0.5),
            "64 x 6 points, 2.5 m (today)": (64, 6, 2.5)}


def measure(model: str, sample: tuple[int, int, float], data_dir: str, steps: int) -> dict:
    """CPU / wall seconds and FLOPs of `steps` training steps of `model` on samples of
    `sample` = (max_polylines, max_points, point_spacing)."""
    import torch
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate
    from omegaconf import OmegaConf
    from torch.utils.flop_counter import FlopCounterMode

    from data_prep.splits import synthetic_split_maker
    from unitraj_awta.config_resolvers import register_resolvers
    from unitraj_awta.losses.schedules import Progress
    from unitraj_awta.module import ForecastModule

    max_polylines, max_points, spacing = sample
    register_resolvers()
    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(str(conf), version_base="1.3"):
        cfg = compose("train", [f"model={model}", "logger=none", "run_dir=/tmp/unused", "run_name=x",
                                f"paths.data_dir={data_dir}", "data.synthetic.train_scenes=100",
                                "data.synthetic.val_scenes=2", f"data.sample.max_polylines={max_polylines}",
                                f"data.sample.max_points={max_points}", f"data.sample.point_spacing={spacing}",
                                "loss=awta"])
    torch.manual_seed(0)
    dm = instantiate(cfg.data, prepare=synthetic_split_maker(OmegaConf.to_container(cfg.data, resolve=True)))
    dm.prepare_data()  # creates the synthetic split, as train.py does
    dm.setup("fit")
    module = ForecastModule.from_config(cfg).train()
    opt = torch.optim.AdamW(module.model.parameters(), lr=1e-4)
    it = iter(dm.train_dataloader())

    def step(batch) -> None:
        pred = module.model(batch)
        loss, _ = module.objective(pred, batch, Progress(epoch=0, step=0, max_epochs=10))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step(next(it))  # warm-up
    cpu = wall = 0.0
    samples = 0
    for _ in range(steps):
        c, w = time.process_time(), time.perf_counter()
        batch = next(it)  # the loader runs in this process: its time is part of the step
        step(batch)
        cpu += time.process_time() - c
        wall += time.perf_counter() - w
        samples += batch.batch_size
    batch = next(it)
    with FlopCounterMode(display=False) as counter:
        step(batch)
    return {"model": model, "max_polylines": max_polylines, "max_points": max_points,
            "point_spacing": spacing, "steps": steps, "samples": samples,
            "cpu_s": cpu, "wall_s": wall, "flops_per_sample": counter.get_total_flops() / batch.batch_size,
            "samples_per_cpu_s": samples / cpu, "samples_per_wall_s": samples / wall}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=int(os.environ.get("BENCH_THREADS", 1)))
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--models", nargs="+", default=["wayformer_tiny", "mtr_tiny"])
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    # FLOP per CPU-second (all threads' CPU time together): other jobs on the machine do not lower it
    peak = matmul_peak(clock=time.process_time)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for model in args.models:
            for label, m in SETTINGS.items():
                r = measure(model, m, tmp, args.steps)
                r["setting"] = label
                r["pct_peak"] = 100 * r["flops_per_sample"] * r["samples"] / r["cpu_s"] / peak
                rows.append(r)
                print(f"{model:16s} {label:40s} {r['samples_per_cpu_s']:7.1f} samples/CPU-s "
                      f"{r['samples_per_wall_s']:7.1f} samples/s wall  {r['flops_per_sample'] / 1e9:.2f} GFLOP/sample "
                      f"{r['pct_peak']:.1f} % of the matmul peak", flush=True)
    out = {"date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), "cpu": cpu_name(),
           "kernels": cpu_kernels(), "threads": args.threads, "load_avg": os.getloadavg(),
           "matmul_peak_flop_per_cpu_s": peak, "rows": rows}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(OUT, out, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
