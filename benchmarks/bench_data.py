"""Data benchmarks: samples built per second per core, cache bytes per sample, random-read samples/s.

    python -m benchmarks.bench_data [--scenes 64]

Runs on synthetic scenes of realistic size (`--dense`: ~80 tracks, ~300 polylines) at the Wayformer and
MTR sample sizes. Writes benchmarks/results/data.json and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from benchmarks.machine import cpu_name
from data_prep.pipeline import run_pipeline
from data_prep.presets import PRESETS
from data_prep.synthetic import SyntheticSource, generate_scene
from unitraj_awta.data.cache import CacheReader
from unitraj_awta.data.dataset import SampleDataset, collate_samples
from unitraj_awta.data.samples import SampleConfig, build_samples

UNITRAJ_BYTES = {"wayformer": 1.51e6, "mtr": 2.11e6}




def bench_preset(name: str, scenes: int, tmp: Path) -> dict:
    cfg = SampleConfig(**PRESETS[name])
    rng_scenes = [generate_scene(np.random.default_rng([0, i]), i, dense=True) for i in range(scenes)]
    t0 = time.perf_counter()
    n_samples = 0
    for s in rng_scenes:
        n_samples += len(build_samples(s, cfg)[0])
    build_s = time.perf_counter() - t0
    out = tmp / name
    t0 = time.perf_counter()
    run_pipeline(SyntheticSource(scenes, dense=True), out, cfg, progress=False)
    pipeline_s = time.perf_counter() - t0
    reader = CacheReader(out)
    per_sample = reader.nbytes() / max(len(reader), 1)
    ds = SampleDataset(str(out))
    res = {"preset": name, "scenes": scenes, "samples": n_samples,
           "samples_per_s_per_core": n_samples / build_s, "ms_per_sample": 1000 * build_s / n_samples,
           "pipeline_scenes_per_s": scenes / pipeline_s, "bytes_per_sample": per_sample,
           "vs_unitraj": per_sample / UNITRAJ_BYTES[name]}
    order = np.random.default_rng(0).permutation(len(ds))
    for workers in (0, 2):
        loader = DataLoader(torch.utils.data.Subset(ds, order.tolist()), batch_size=32, num_workers=workers,
                            collate_fn=collate_samples)
        t0 = time.perf_counter()
        n = sum(b.batch_size for b in loader)
        res[f"read_samples_per_s_{workers}w"] = n / (time.perf_counter() - t0)
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=64)
    args = ap.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        rows = [bench_preset(p, args.scenes, Path(tmp)) for p in ("wayformer", "mtr")]
    meta = {"machine": cpu_name(), "date": time.strftime("%Y-%m-%d"), "torch": torch.__version__}
    Path("benchmarks/results").mkdir(parents=True, exist_ok=True)
    Path("benchmarks/results/data.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print(f"machine: {meta['machine']}, {meta['date']}")
    print("| preset | samples/s/core (build) | ms/sample | pipeline scenes/s | KB/sample | vs UniTraj | "
          "read samples/s (0 workers) | (2 workers) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['preset']} | {r['samples_per_s_per_core']:.0f} | {r['ms_per_sample']:.2f} | "
              f"{r['pipeline_scenes_per_s']:.1f} | {r['bytes_per_sample'] / 1e3:.1f} | {r['vs_unitraj']:.3f}x | "
              f"{r['read_samples_per_s_0w']:.0f} | {r['read_samples_per_s_2w']:.0f} |")


if __name__ == "__main__":
    main()
