"""Cache benchmarks: bytes against the raw input, and random reads against the training step's needs.

    python -m benchmarks.bench_cache [--scenes 12] [--reads 400]

1. cache / raw bytes on the real shared samples (`../shared/data/av2/`, `../shared/data/womd/`) and on
   dense synthetic scenes exported to AV2 / WOMD with `data_prep/writers.py`, at the Wayformer and MTR
   sizes; beside it the bytes the same arrays take uncompressed (what schema 2 stored).
2. Random reads (`CacheReader[i]`, and `SampleDataset[i]` with the load-time features) in one process,
   one thread, on a dense synthetic cache, against what the paper-size training step consumes:
   batch / step time from `benchmarks/results/models.json` (this CPU) and the paper's ~750 samples/s
   per GPU (MTR on AV2, 8x A100), as the DataLoader workers needed for 10x that.

Writes benchmarks/results/cache.json and prints markdown tables.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.synthetic_exports import write_synthetic_exports
from data_prep.av2 import Av2Source
from data_prep.pipeline import run_pipeline
from data_prep.presets import sample_config
from data_prep.synthetic import SyntheticSource
from data_prep.womd import WomdSource
from unitraj_awta.data.cache import CacheReader
from unitraj_awta.data.cache_columns import read_column
from unitraj_awta.data.dataset import SampleDataset
from unitraj_awta.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"  # ../shared/data beside the repository (--shared to point elsewhere)
PAPER_GPU_SAMPLES_PER_S = 750.0  # MTR on AV2, 8x A100 (the paper's figure, per GPU)


def _dir_bytes(path: Path) -> int:
    p = Path(path)
    return p.stat().st_size if p.is_file() else sum(f.stat().st_size for f in p.rglob("*") if f.is_file())


def _uncompressed_bytes(cache: Path) -> int:
    """Bytes of the same arrays stored plain (schema 2 stored them so), headers ignored."""
    total = 0
    for shard in sorted(cache.glob("shard_*")):
        names = {p.name.split(".")[0] for p in shard.glob("*.npy")}
        total += sum(read_column(shard, n).nbytes for n in names)
    return total


def sizes(raw: Path, make_source, preset: str, out: Path, what: str) -> dict:
    run_pipeline(make_source(), out, sample_config(preset), progress=False)
    reader = CacheReader(out)
    raw_b, cache_b = _dir_bytes(raw), reader.nbytes()
    return {"kind": "size", "input": what, "preset": preset, "samples": len(reader), "raw_bytes": raw_b, "cache_bytes": cache_b,
            "cache_over_raw": cache_b / raw_b, "uncompressed_over_raw": _uncompressed_bytes(out) / raw_b,
            "bytes_per_sample": cache_b / max(len(reader), 1)}


def _rate(fn, n: int, order: np.ndarray, repeats: int = 3) -> float:
    """Median reads/s over `repeats` passes of `n` random indices (CPU time of this process)."""
    rates = []
    for r in range(repeats):
        idx = order[r * n:(r + 1) * n] if len(order) >= (r + 1) * n else np.resize(np.roll(order, r), n)
        t0 = time.process_time()
        for i in idx:
            fn(int(i))
        rates.append(n / (time.process_time() - t0))
    return float(np.median(rates))


def reads(preset: str, scenes: int, n: int, tmp: Path, step: dict | None) -> dict:
    out = tmp / f"reads-{preset}"
    run_pipeline(SyntheticSource(scenes, dense=True), out, sample_config(preset), progress=False)
    reader, ds = CacheReader(out), SampleDataset(str(out))
    order = np.random.default_rng(0).permutation(len(reader) * 3) % len(reader)
    row = {"kind": "reads", "preset": preset, "samples": len(reader),
           "reader_reads_per_s": _rate(reader.__getitem__, n, order),
           "dataset_reads_per_s": _rate(ds.__getitem__, n, order)}
    if step:
        row["cpu_step_consumes_per_s"] = step["batch"] / step["step_s"]
        row["reads_over_cpu_step"] = row["dataset_reads_per_s"] / row["cpu_step_consumes_per_s"]
    row["workers_for_10x_paper_gpu"] = 10 * PAPER_GPU_SAMPLES_PER_S / row["dataset_reads_per_s"]
    return row


def _model_steps() -> dict[str, dict]:
    path = ROOT / "benchmarks" / "results" / "models.json"
    if not path.is_file():
        return {}
    rows = json.loads(path.read_text()).get("rows", [])
    return {r["config"]: r for r in rows if not r.get("bf16_autocast") and r["config"] in ("wayformer", "mtr")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=12, help="dense synthetic scenes (exports and read cache)")
    ap.add_argument("--reads", type=int, default=400, help="random reads per pass")
    ap.add_argument("--shared", type=Path, default=SHARED, help="the shared sample data (av2/, womd/)")
    args = ap.parse_args()
    shared = args.shared
    torch.set_num_threads(1)
    steps = _model_steps()
    size_rows, read_rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_synthetic_exports(tmp, args.scenes)
        inputs = [("av2 (real sample)", shared / "av2", lambda: Av2Source(shared / "av2")),
                  ("womd (real sample)", shared / "womd", lambda: WomdSource(shared / "womd")),
                  ("av2 (synthetic export)", tmp / "av2_raw", lambda: Av2Source(tmp / "av2_raw")),
                  ("womd (synthetic export)", tmp / "womd_raw", lambda: WomdSource(tmp / "womd_raw"))]
        for k, (what, raw, make) in enumerate(inputs):
            if not raw.exists():
                print(f"skipped {what}: {raw} missing")
                continue
            for preset in ("wayformer", "mtr"):
                size_rows.append(sizes(raw, make, preset, tmp / f"sizes-{k}-{preset}", what))
        for preset in ("wayformer", "mtr"):
            read_rows.append(reads(preset, args.scenes, args.reads, tmp, steps.get(preset)))
    meta = {"machine": cpu_name(), "date": time.strftime("%Y-%m-%d"), "torch": torch.__version__,
            "command": f"python -m benchmarks.bench_cache --scenes {args.scenes} --reads {args.reads}"}
    (ROOT / "benchmarks" / "results").mkdir(parents=True, exist_ok=True)
    (ROOT / "benchmarks" / "results" / "cache.json").write_text(
        json.dumps({"meta": meta, "rows": size_rows + read_rows}, indent=2))
    print(f"machine: {meta['machine']}, {meta['date']}; {meta['command']}")
    print("| input | preset | samples | raw KB | cache KB | cache / raw | uncompressed / raw | KB/sample |")
    print("|---|---|---|---|---|---|---|---|")
    for r in size_rows:
        print(f"| {r['input']} | {r['preset']} | {r['samples']} | {r['raw_bytes'] / 1e3:.0f} | "
              f"{r['cache_bytes'] / 1e3:.0f} | {r['cache_over_raw']:.2f} | {r['uncompressed_over_raw']:.2f} | "
              f"{r['bytes_per_sample'] / 1e3:.1f} |")
    print("\n| preset | reader reads/s | dataset reads/s (features) | CPU step consumes/s | reads / CPU step | "
          "workers for 10x 750/s |")
    print("|---|---|---|---|---|---|")
    for r in read_rows:
        print(f"| {r['preset']} | {r['reader_reads_per_s']:.0f} | {r['dataset_reads_per_s']:.0f} | "
              f"{r.get('cpu_step_consumes_per_s', float('nan')):.2f} | {r.get('reads_over_cpu_step', float('nan')):.0f}x | "
              f"{r['workers_for_10x_paper_gpu']:.1f} |")


if __name__ == "__main__":
    main()
