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


DATA = "python -m benchmarks.bench_data --scenes 48"
READERS = "python -m benchmarks.bench_readers --scenes 30"
LOSSES = "python -m benchmarks.bench_losses"
MODELS = "python -m benchmarks.bench_models --bf16"

GOALS = [
    Goal("cache", "bytes / sample, Wayformer sizes", "data", DATA, _get("vs_unitraj", preset="wayformer"),
         "x UniTraj", "UniTraj 1.51 MB / sample", "<= 0.2x", lambda v: v <= 0.2),
    Goal("cache", "bytes / sample, MTR sizes", "data", DATA, _get("vs_unitraj", preset="mtr"),
         "x UniTraj", "UniTraj 2.11 MB / sample", "<= 0.2x", lambda v: v <= 0.2),
    Goal("cache", "samples built / s / core (synthetic, dense)", "data", DATA,
         _get("samples_per_s_per_core", preset="wayformer"), "samples/s", "-", "-", None),
    Goal("loader", "random reads / s, 0 workers", "data", DATA, _get("read_samples_per_s_0w", preset="wayformer"),
         "samples/s", "-", "-", None),
    *[Goal("preprocessing", f"{label}, {preset} sizes (CPU ms / sample, 1 thread)", "data", DATA,
           _get("speedup_vs_unitraj", input=name, preset=preset), "x faster",
           "UniTraj on the same input (source in BENCHMARKS.md)", ">= 5x", lambda v: v >= 5.0)
      for name, label in [("nuscenes61", "UniTraj's 61 nuScenes samples"),
                          ("womd_scenarionet", "WOMD scenario as ScenarioNet")]
      for preset in ("wayformer", "mtr")],
    *[Goal("preprocessing", f"{src} cache / raw bytes, {preset} sizes", "readers", READERS,
           _get("cache_over_raw", source=src, preset=preset), "x raw", "raw files", "<= 0.5x", lambda v: v <= 0.5)
      for src in ("av2", "womd", "scenarionet") for preset in ("wayformer", "mtr")],
    Goal("loss", "aWTA objective fwd+bwd, K = 6 (CPU time)", "losses", LOSSES,
         _get("speedup_cpu", case="wayformer-style (C=5, 1 layer)", K=6), "x faster", "per-mode loop (official)",
         ">= 4x", lambda v: v >= 4.0),
    Goal("loss", "aWTA objective fwd+bwd, K = 64 (CPU time)", "losses", LOSSES,
         _get("speedup_cpu", case="wayformer-style (C=5, 1 layer)", K=64), "x faster",
         "per-mode loop (official)", ">= 20x", lambda v: v >= 20.0),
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

GPU_NOTE = ("GPU (bf16 step of the paper-size models, samples/s/GPU against the paper's ~750 samples/s/GPU "
            "for MTR on AV2 with 8x A100): not measured. No GPU machine was lent to the sessions so far, and "
            "`bench_models` measures on the CPU only.")


def _meta(doc: dict) -> str:
    meta = doc.get("meta", doc)
    machine = meta.get("machine") or meta.get("cpu") or "?"
    return f"{machine}, {meta.get('date', '?')}"


def build(results: Path) -> str:
    lines = ["| area | measure | ours | anchor | goal | met | machine, date | command |",
             "|---|---|---|---|---|---|---|---|"]
    for g in GOALS:
        path = results / f"{g.result}.json"
        if not path.is_file():
            lines.append(f"| {g.area} | {g.measure} | not measured | {g.anchor} | {g.goal} | - | - | `{g.command}` |")
            continue
        doc = json.loads(path.read_text())
        v = g.value(doc.get("rows", []))
        if v is None:
            shown, met = "no row", "-"
        else:
            shown = f"{v:.3g} {g.unit}"
            met = "-" if g.met is None else ("**yes**" if g.met(v) else "**no**")
        lines.append(f"| {g.area} | {g.measure} | {shown} | {g.anchor} | {g.goal} | {met} | {_meta(doc)} | "
                     f"`{g.command}` |")
    return "\n".join(lines) + "\n\n" + GPU_NOTE + "\n"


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
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
