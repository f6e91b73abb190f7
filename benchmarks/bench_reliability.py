"""Cost of the reliability checks (docs/failures.md), each against what it guards, in the same run:

- `NonFiniteGuard`'s gradient check per optimizer step vs the model's forward + backward of one batch;
- the TFRecord resynchronisation scan (`next_valid_record`) in MiB/s, over 16 MiB of real WOMD payload
  bytes holding no record header (the worst case: it scans to the end).

    python -m benchmarks.bench_reliability [--model wayformer_tiny] [--batch 16] [--repeats 20]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from types import SimpleNamespace

import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from unitraj_awta.config_resolvers import register_resolvers
from unitraj_awta.guards import NonFiniteGuard
from unitraj_awta.machine import cpu_name
from unitraj_awta.optim import network_config

REPO = Path(__file__).resolve().parents[1]


def synthetic_batch(size: int):
    """One collated batch of `size` samples from a small synthetic cache (built in a temporary folder)."""
    import tempfile

    from data_prep.pipeline import run_pipeline
    from data_prep.synthetic import SyntheticSource
    from unitraj_awta.data.dataset import SampleDataset, collate_samples
    from unitraj_awta.data.samples import SampleConfig

    out = Path(tempfile.mkdtemp()) / "cache"
    run_pipeline(SyntheticSource(max(4, size // 2), seed=0), out, SampleConfig(), progress=False)
    ds = SampleDataset(str(out), SampleConfig())
    return collate_samples([ds[i] for i in range(min(size, len(ds)))])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="wayformer_tiny")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    torch.manual_seed(0)
    register_resolvers()
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("train", [f"model={args.model}", "run_dir=/tmp/unused", "run_name=x"])
    model = instantiate(network_config(cfg.model))
    batch = synthetic_batch(args.batch)
    guard = NonFiniteGuard()
    guard.on_train_batch_start(SimpleNamespace(global_step=0, current_epoch=0), model, batch, 0)

    def step() -> None:
        model.zero_grad(set_to_none=True)
        pred = model(batch)
        pred.trajs.float().square().mean().backward()

    step()
    fb, guard_s = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        step()
        fb.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        guard.on_before_optimizer_step(None, model, None)
        guard_s.append(time.perf_counter() - t0)
    fb.sort(), guard_s.sort()
    med_fb, med_guard = fb[len(fb) // 2], guard_s[len(guard_s) // 2]
    print(json.dumps({"model": args.model, "batch": args.batch, "params": sum(p.numel() for p in model.parameters()),
                      "forward_backward_ms": 1000 * med_fb, "guard_ms": 1000 * med_guard,
                      "guard_share": med_guard / med_fb, "resync_scan_mib_per_s": resync_scan_speed(),
                      "machine": cpu_name(), "date": time.strftime("%Y-%m-%d")}, indent=2))


def resync_scan_speed(mib: int = 16) -> float:
    """MiB/s of `next_valid_record` over `mib` MiB of a real WOMD payload repeated (no record in it)."""
    import tempfile

    from data_prep.tfrecord import next_valid_record

    raw = (Path("/work/shared/data/womd/motion_data_one_scenario.tfrecord")).read_bytes()[12:-4]
    data = (raw * (mib * 2**20 // len(raw) + 1))[: mib * 2**20]
    path = Path(tempfile.mkdtemp()) / "no_record.bin"
    path.write_bytes(data)
    t0 = time.perf_counter()
    assert next_valid_record(path, 0) is None
    return mib / (time.perf_counter() - t0)


if __name__ == "__main__":
    main()
