"""Data benchmarks: samples built per second per core, cache bytes per sample, random-read samples/s,
and preprocessing time per sample against UniTraj on the same inputs.

    python -m benchmarks.bench_data [--scenes 64] [--repeat 5]
        [--unitraj-python PY --unitraj UNITRAJ_CHECKOUT]   # measure UniTraj's anchor in the same run
        [--only-preprocessing | --only-cache]              # refresh one part, keep the other's rows

Cache and loader rows: synthetic scenes of realistic size (`--dense`: ~80 tracks, ~300 polylines) at the
Wayformer and MTR sample sizes. Preprocessing rows (read + sample building, CPU ms per sample, one
thread, median of `--repeat` passes), on the two inputs UniTraj is compared on:
- `nuscenes61`: UniTraj's own 61 nuScenes samples (../shared/data/scenarionet/unitraj_nuscenes61);
- `womd_scenarionet`: the real WOMD scenario (../shared/data/womd), written as a ScenarioNet database by
  `data_prep/scenarionet_writer.py` with no tracks to predict, so both sides apply their agent filter.
The anchor is UniTraj's own preprocessing (`benchmarks/unitraj_anchor.py`) on that very input: measured
in this run when `--unitraj-python` / `--unitraj` are given, else the figure recorded for that input
(`RECORDED_UNITRAJ`, with its source). Writes benchmarks/results/data.json and prints markdown tables.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from data_prep.pipeline import run_pipeline
from data_prep.presets import sample_config
from data_prep.scenarionet import ScenarioNetSource
from data_prep.scenarionet_writer import write_scenarionet_database
from data_prep.synthetic import SyntheticSource, generate_scene
from data_prep.womd import WomdSource
from unitraj_awta.data.cache import CacheReader, write_json_atomic
from unitraj_awta.data.dataset import SampleDataset, collate_samples
from unitraj_awta.data.samples import build_samples
from unitraj_awta.machine import cpu_name

UNITRAJ_BYTES = {"wayformer": 1.51e6, "mtr": 2.11e6}
# ../shared/data beside the repository (CI's layout), else the workspace's copy
SHARED = next((p for p in (Path(__file__).resolve().parents[2] / "shared" / "data", Path("/work/shared/data"))
               if p.is_dir()), Path(__file__).resolve().parents[2] / "shared" / "data")
ROOT = Path(__file__).resolve().parents[1]
# UniTraj's CPU ms per sample (read + preprocess + process + postprocess, one thread), recorded for
# these very inputs; used when UniTraj is not run in the same run
RECORDED_UNITRAJ = {
    ("nuscenes61", "wayformer"): (57.4, "../shared/data/README.md (2-core Xeon, median of 7, 2026-12-14)"),
    ("nuscenes61", "mtr"): (67.9, "../shared/data/README.md (2-core Xeon, median of 7, 2026-12-14)"),
}


def _preprocessing_inputs(tmp: Path) -> dict[str, Path]:
    womd = WomdSource(SHARED / "womd" / "motion_data_one_scenario.tfrecord")
    scenes = [s for item in womd.work_items() for s in womd.read(item)]
    return {"nuscenes61": SHARED / "scenarionet" / "unitraj_nuscenes61",
            "womd_scenarionet": write_scenarionet_database(scenes, tmp / "womd_scenarionet")}


def ours_ms_per_sample(db: Path, preset: str, repeat: int) -> tuple[float, int]:
    """Median over `repeat` passes of CPU ms per sample: read every scenario + build its samples."""
    cfg = sample_config(preset, source="scenarionet")
    source = ScenarioNetSource(db)
    items = source.work_items()
    runs, n = [], 0
    for _ in range(repeat):
        n, t0 = 0, time.process_time()
        for item in items:
            for scene in source.read(item):
                n += len(build_samples(scene, cfg)[0])
        runs.append(1000.0 * (time.process_time() - t0) / max(n, 1))
    return statistics.median(runs), n


def unitraj_ms_per_sample(python: str, unitraj: str, db: Path, repeat: int) -> dict:
    """UniTraj's figure on `db`, measured now by `benchmarks/unitraj_anchor.py` in `python`."""
    out = subprocess.run([python, str(ROOT / "benchmarks" / "unitraj_anchor.py"), "--unitraj", unitraj,
                          "--db", str(db), "--repeat", str(repeat)], capture_output=True, text=True,
                         env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_preprocessing(tmp: Path, repeat: int, unitraj_python: str | None, unitraj: str | None) -> list[dict]:
    """Ours and (when given) UniTraj's passes alternate, so a change of load hits both alike."""
    rows = []
    for name, db in _preprocessing_inputs(tmp).items():
        ours: dict[str, list[float]] = {"wayformer": [], "mtr": []}
        theirs: dict[str, list[float]] = {"wayformer": [], "mtr": []}
        n_ours, n_theirs = {}, {}
        for _ in range(repeat):
            if unitraj_python:
                got = unitraj_ms_per_sample(unitraj_python, unitraj, db, 1)
                for preset in theirs:
                    theirs[preset].append(got[preset]["ms_per_sample"])
                    n_theirs[preset] = got[preset]["samples"]
            for preset in ours:
                ms, n_ours[preset] = ours_ms_per_sample(db, preset, 1)
                ours[preset].append(ms)
        for preset in ("wayformer", "mtr"):
            ms = statistics.median(ours[preset])
            if unitraj_python:
                anchor = statistics.median(theirs[preset])
                source = "measured in this run, passes alternating with ours (benchmarks/unitraj_anchor.py)"
            else:
                anchor, source = RECORDED_UNITRAJ.get((name, preset), (None, "not recorded for this input"))
            rows.append({"input": name, "preset": preset, "samples": n_ours[preset], "ms_per_sample": ms,
                         "unitraj_ms_per_sample": anchor, "unitraj_samples": n_theirs.get(preset),
                         "anchor_source": source, "speedup_vs_unitraj": anchor / ms if anchor else None})
    return rows


def bench_preset(name: str, scenes: int, tmp: Path) -> dict:
    cfg = sample_config(name)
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


def is_preprocessing_row(row: dict) -> bool:
    """Preprocessing rows name their `input`; cache / loader rows do not."""
    return "input" in row


def merge_results(old: dict, meta: dict, rows: list[dict], pre: list[dict], keep: str | None) -> dict:
    """The new data.json: this run's cache `rows` and preprocessing rows `pre`, except the part named by
    `keep` ("cache" | "preprocessing" | None), which is taken from the `old` file. meta["part_dates"] says
    when each part was measured; meta["date"] names the kept part's date when it differs."""
    today = meta["date"]
    dates = {"cache": today, "preprocessing": today}
    if keep is not None:
        kept = [r for r in old.get("rows", []) if is_preprocessing_row(r) == (keep == "preprocessing")]
        old_meta = old.get("meta", {})
        if kept:
            dates[keep] = old_meta.get("part_dates", {}).get(keep) or str(old_meta.get("date", "?")).split(" ")[0]
        rows, pre = (kept, pre) if keep == "cache" else (rows, kept)
    date = today if keep is None or dates[keep] == today else f"{today} ({keep} rows {dates[keep]})"
    return {"meta": {**meta, "date": date, "part_dates": dates}, "rows": rows + pre}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=5, help="passes over each preprocessing input (median)")
    ap.add_argument("--unitraj-python", help="a python with UniTraj's needs (see benchmarks/unitraj_anchor.py)")
    ap.add_argument("--unitraj", help="a vita-epfl/UniTraj checkout (dea7c74)")
    only = ap.add_mutually_exclusive_group()
    only.add_argument("--only-preprocessing", action="store_true",
                      help="skip the cache and loader rows (kept from the last run's file)")
    only.add_argument("--only-cache", action="store_true",
                      help="skip the preprocessing rows (kept from the last run's file): the loader rows are "
                           "wall-clock throughput, to be measured on a quiet machine")
    args = ap.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        rows = [] if args.only_preprocessing else [bench_preset(p, args.scenes, Path(tmp)) for p in ("wayformer", "mtr")]
        pre = [] if args.only_cache else bench_preprocessing(Path(tmp), args.repeat, args.unitraj_python, args.unitraj)
    meta = {"machine": cpu_name(), "date": time.strftime("%Y-%m-%d"), "torch": torch.__version__,
            "load_avg_1min": os.getloadavg()[0]}
    path = Path("benchmarks/results/data.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    old = json.loads(path.read_text()) if path.is_file() else {}
    keep = "cache" if args.only_preprocessing else "preprocessing" if args.only_cache else None
    doc = merge_results(old, meta, rows, pre, keep)
    write_json_atomic(path, doc)
    pre = [r for r in doc["rows"] if is_preprocessing_row(r)]  # what the file now holds, kept rows included
    rows = [r for r in doc["rows"] if not is_preprocessing_row(r)]
    print(f"machine: {meta['machine']}, {meta['date']}")
    print("| input | preset | samples (ours / UniTraj) | ours ms/sample | UniTraj ms/sample | speed-up | anchor |")
    print("|---|---|---|---|---|---|---|")
    for r in pre:
        anchor = f"{r['unitraj_ms_per_sample']:.1f}" if r["unitraj_ms_per_sample"] else "–"
        speed = f"{r['speedup_vs_unitraj']:.1f}x" if r["speedup_vs_unitraj"] else "–"
        print(f"| {r['input']} | {r['preset']} | {r['samples']} / {r['unitraj_samples'] or '–'} | "
              f"{r['ms_per_sample']:.2f} | {anchor} | {speed} | {r['anchor_source']} |")
    print("| preset | samples/s/core (build) | ms/sample | pipeline scenes/s | KB/sample | vs UniTraj | "
          "read samples/s (0 workers) | (2 workers) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['preset']} | {r['samples_per_s_per_core']:.0f} | {r['ms_per_sample']:.2f} | "
              f"{r['pipeline_scenes_per_s']:.1f} | {r['bytes_per_sample'] / 1e3:.1f} | {r['vs_unitraj']:.3f}x | "
              f"{r['read_samples_per_s_0w']:.0f} | {r['read_samples_per_s_2w']:.0f} |")


if __name__ == "__main__":
    main()
