"""The performance report: every number the benchmarks measure, beside its anchor and its goal.

    python -m benchmarks.performance_report [--results benchmarks/results] [--out docs/performance.md]

Reads the JSON files the `bench_*` scripts write (`make bench` runs them, then this) and writes one
Markdown table. A result file that is missing gives a row that says which command makes it, so the
report never shows a number that was not measured. Goals and anchors are the ones the issues set:
UniTraj measured on the same machine, or its published per-sample cache sizes.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from unitraj_awta.atomic_io import write_text_atomic

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Goal:
    """One line of the report. `value` reads the measured number from the result file's rows."""

    area: str
    measure: str
    result: str  # result file stem in benchmarks/results
    command: str
    value: Callable[[list[dict]], float | None]
    unit: str
    anchor: str
    goal: str
    met: Callable[[float], bool] | None


def _row(rows: list[dict], **match) -> dict | None:
    return next((r for r in rows if all(r.get(k) == v for k, v in match.items())), None)


def _get(key: str, **match) -> Callable[[list[dict]], float | None]:
    def read(rows: list[dict]) -> float | None:
        r = _row(rows, **match)
        return None if r is None or r.get(key) is None else float(r[key])
    return read


def _scaled(f: Callable[[list[dict]], float | None], scale: float) -> Callable[[list[dict]], float | None]:
    return lambda rows: None if f(rows) is None else f(rows) * scale


DATA = "python -m benchmarks.bench_data --scenes 48 --only-cache"  # wall-clock rows: on a quiet machine
DATA_PRE = "python -m benchmarks.bench_data --only-preprocessing --unitraj-python PY --unitraj UNITRAJ"
READERS = "python -m benchmarks.bench_readers --scenes 30"
LOSSES = "python -m benchmarks.bench_losses"
MODELS = "python -m benchmarks.bench_models --bf16"
CACHE = "python -m benchmarks.bench_cache --scenes 12 --reads 400"

GOALS = [
    Goal("cache", "bytes / sample, Wayformer sizes", "data", DATA, _get("vs_unitraj", preset="wayformer"),
         "x UniTraj", "UniTraj 1.51 MB / sample", "<= 0.2x", lambda v: v <= 0.2),
    Goal("cache", "bytes / sample, MTR sizes", "data", DATA, _get("vs_unitraj", preset="mtr"),
         "x UniTraj", "UniTraj 2.11 MB / sample", "<= 0.2x", lambda v: v <= 0.2),
    Goal("cache", "samples built / s / core (synthetic, dense)", "data", DATA,
         _get("samples_per_s_per_core", preset="wayformer"), "samples/s", "-", "-", None),
    Goal("loader", "random reads / s, 0 workers", "data", DATA, _get("read_samples_per_s_0w", preset="wayformer"),
         "samples/s", "-", "-", None),
    *[Goal("preprocessing", f"{label}, {preset} sizes (CPU ms / sample, 1 thread)", "data", DATA_PRE,
           _get("speedup_vs_unitraj", input=name, preset=preset), "x faster",
           "UniTraj on the same input (source in BENCHMARKS.md)", ">= 5x", lambda v: v >= 5.0)
      for name, label in [("nuscenes61", "UniTraj's 61 nuScenes samples"),
                          ("womd_scenarionet", "WOMD scenario as ScenarioNet")]
      for preset in ("wayformer", "mtr")],
    *[Goal("preprocessing", f"{src} cache / raw bytes, {preset} sizes", "readers", READERS,
           _get("cache_over_raw", source=src, preset=preset), "x raw", "raw files", "<= 0.5x", lambda v: v <= 0.5)
      for src in ("scenarionet",) for preset in ("wayformer", "mtr")],  # av2, womd: bench_cache
    *[Goal("cache", f"{src} cache / raw bytes, {preset} sizes", "cache", CACHE,
           _get("cache_over_raw", kind="size", input=src, preset=preset), "x raw", "raw files", "<= 0.5x",
           lambda v: v <= 0.5)
      for src in ("av2 (real sample)", "womd (real sample)", "av2 (synthetic export)", "womd (synthetic export)")
      for preset in ("wayformer", "mtr")],
    *[Goal("loader", f"random reads (with features) / training-step consumption, {preset} paper size", "cache",
           CACHE, _get("reads_over_cpu_step", kind="reads", preset=preset), "x", "fp32 step on this CPU", ">= 10x",
           lambda v: v >= 10.0) for preset in ("wayformer", "mtr")],
    *[Goal("loss", f"aWTA objective fwd+bwd, {case} shapes, K = {K}, {th} thread{'s' if th > 1 else ''}: "
           "ours / official WTA path", "losses", LOSSES,
           _get("ours_over_official_wta", case=case, K=K, threads=th), "x (time)",
           "official WTA path, same input, same run", "<= 1", lambda v: v <= 1.0)
      for case in ("wayformer", "mtr") for K in (6, 64) for th in (1, 2)],
    *[Goal("loss", f"aWTA objective fwd+bwd, {case} shapes, K = {K}, {th} thread{'s' if th > 1 else ''}: "
           "speed-up", "losses", LOSSES, _get("speedup_vs_official_awta", case=case, K=K, threads=th),
           "x faster", "official aWTA structure, same input, same run", goal, met)
      for case, K, goal, met in (("wayformer", 6, "-", None),  # its goal: no dearer than the WTA path
                                 ("wayformer", 64, ">= 20x", lambda v: v >= 20.0),
                                 ("mtr", 6, ">= 5x", lambda v: v >= 5.0),
                                 ("mtr", 64, ">= 20x", lambda v: v >= 20.0))
      for th in (1, 2)],
    *[Goal("loss", f"aWTA objective, {case} shapes, K = 64, {th} thread{'s' if th > 1 else ''}: "
           "fraction of the copy bandwidth", "losses", LOSSES,
           _scaled(_get("ours_fraction_of_bandwidth", case=case, K=64, threads=th), 100.0), "%",
           "bytes it must move / copy GB/s, same run", "-", None)
      for case in ("wayformer", "mtr") for th in (1, 2)],
    Goal("training step", "Wayformer paper size, batch 32, fp32", "models", MODELS,
         _get("step_s", config="wayformer", bf16_autocast=False), "s", "UniTraj 17.8 s", "<= 6 s",
         lambda v: v <= 6.0),
    Goal("training step", "Wayformer paper size, batch 32, fp32, peak RSS", "models", MODELS,
         _scaled(_get("peak_rss_bytes", config="wayformer", bf16_autocast=False), 1e-9), "GB",
         "UniTraj 9.6 GB", "<= 3.2 GB", lambda v: v <= 3.2),
    Goal("training step", "MTR paper size (6 queries), batch 32, fp32", "models", MODELS,
         _get("step_s", config="mtr", bf16_autocast=False), "s", "UniTraj: cannot run on CPU", "runs on CPU",
         lambda v: v > 0),
    Goal("training step", "MTR paper size (6 queries), batch 32, bf16 autocast", "models", MODELS,
         _get("step_s", config="mtr", bf16_autocast=True), "s", "-", "-", None),
]

GPU = "python -m benchmarks.gpu_step"
NO_GPU = "not measured: no GPU lent"
#: rows read from benchmarks/results/gpu.json (`make bench-gpu` on a GPU machine)
GPU_GOALS = [
    Goal("GPU", "MTR paper size, bf16 training step, samples/s/GPU", "gpu", GPU,
         _get("samples_per_s", config="mtr"), "samples/s", "paper ~750 samples/s/GPU (MTR, AV2, 8x A100)",
         ">= 750", lambda v: v >= 750.0),
    Goal("GPU", "MTR paper size, bf16 training step, peak memory", "gpu", GPU,
         _scaled(_get("peak_memory_bytes", config="mtr"), 1e-9), "GB", "-", "-", None),
    Goal("GPU", "Wayformer paper size, bf16 training step, samples/s/GPU", "gpu", GPU,
         _get("samples_per_s", config="wayformer"), "samples/s", "-", "-", None),
    Goal("GPU", "Wayformer paper size, bf16 training step, peak memory", "gpu", GPU,
         _scaled(_get("peak_memory_bytes", config="wayformer"), 1e-9), "GB", "-", "-", None),
]


def _gpu_objective(doc: dict) -> list[str]:
    rows = []
    for r in doc.get("objective", []):
        rows.append(f"| GPU | aWTA objective, {r['case']} shapes, K = {r['K']}: ours / official WTA path | "
                    f"{r['ours_over_official_wta']:.3g} x (time) | official WTA path, same run | <= 1 | "
                    f"{'**yes**' if r['ours_over_official_wta'] <= 1 else '**no**'} | {_meta(doc)} | `{GPU}` |")
    return rows


def _meta(doc: dict) -> str:
    meta = doc.get("meta", doc)
    machine = meta.get("machine") or meta.get("cpu") or "?"
    return f"{machine}, {meta.get('date', '?')}"


def _loader_vs_step(results: Path) -> list[str]:
    """DataLoader random reads (bench_data) against what a training step consumes (bench_models on this
    CPU; the paper's GPU throughput): the loader must keep ahead of the step."""
    data, models = results / "data.json", results / "models.json"
    if not (data.is_file() and models.is_file()):
        return ["Loader against the step: needs `" + DATA + "` and `" + MODELS + "`."]
    # the cache rows (the preprocessing rows, which name their "input", have no reads)
    d = {r.get("preset"): r for r in json.loads(data.read_text()).get("rows", []) if "input" not in r}
    steps = [r for r in json.loads(models.read_text()).get("rows", []) if not r.get("bf16_autocast")]
    workers = sorted({int(k.split("_")[-1][:-1]) for r in d.values() for k in r if k.startswith("read_samples_per_s_")})
    lines = ["Loader against the step: DataLoader random reads (`" + DATA + "`, batch 32) per second against "
             "the samples per second each training step consumes (`" + MODELS + "`, fp32, batch 32 / step "
             "time) and a GPU at the paper's MTR throughput; (x) = how many times the step's need.", "",
             "| consumer | samples/s it needs | " + " | ".join(f"loader, {w} workers (x)" for w in workers) + " |",
             "|---|---|" + "---|" * len(workers)]
    consumers = [(f"{r['config']} step, CPU ({r['batch']} / {r['step_s']:.2f} s)", r["batch"] / r["step_s"],
                  "mtr" if r["config"].startswith("mtr") else "wayformer") for r in steps]
    consumers.append(("MTR on one A100 (paper, ~750 / s)", 750.0, "mtr"))
    for name, need, preset in consumers:
        row = d.get(preset, {})
        cells = []
        for w in workers:
            have = row.get(f"read_samples_per_s_{w}w")
            cells.append("-" if have is None else f"{have:.0f} ({have / need:.1f}x)")
        lines.append(f"| {name} | {need:.1f} | " + " | ".join(cells) + " |")
    return lines


def _goal_line(g: Goal, results: Path, missing: str | None = None) -> str:
    path = results / f"{g.result}.json"
    if not path.is_file():
        return f"| {g.area} | {g.measure} | {missing or 'not measured'} | {g.anchor} | {g.goal} | - | - | `{g.command}` |"
    doc = json.loads(path.read_text())
    v = g.value(doc.get("rows", []))
    if v is None:
        shown, met = "no row", "-"
    else:
        shown = f"{v:.3g} {g.unit}"
        met = "-" if g.met is None else ("**yes**" if g.met(v) else "**no**")
    return f"| {g.area} | {g.measure} | {shown} | {g.anchor} | {g.goal} | {met} | {_meta(doc)} | `{g.command}` |"


def build(results: Path) -> str:
    lines = ["| area | measure | ours | anchor | goal | met | machine, date | command |",
             "|---|---|---|---|---|---|---|---|"]
    lines += [_goal_line(g, results) for g in GOALS]
    lines += [_goal_line(g, results, NO_GPU) for g in GPU_GOALS]
    gpu = results / "gpu.json"
    if gpu.is_file():
        lines += _gpu_objective(json.loads(gpu.read_text()))
    else:
        lines.append(f"| GPU | aWTA objective on the GPU (ours / official WTA path, speed-up) | {NO_GPU} | "
                     f"official structures, same run | <= 1 | - | - | `{GPU}` |")
    loader = _loader_vs_step(results)
    return "\n".join(lines) + "\n\n" + "\n".join(loader) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "performance.md"))
    args = ap.parse_args(argv)
    text = ("# Performance report\n\nGenerated by `python -m benchmarks.performance_report` from the result "
            "files of `make bench`; details, caveats and the load on the machine in BENCHMARKS.md.\n\n"
            + build(Path(args.results)))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
