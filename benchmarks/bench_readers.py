"""Reader + sample-builder throughput per source, peak RSS of a CLI run, cache bytes / raw bytes.

    python -m benchmarks.bench_readers [--scenes 40]

AV2 and WOMD run on synthetic scenes of realistic size (~80 tracks, ~300 polylines) exported with
`data_prep/writers.py`; ScenarioNet runs on the two real nuScenes scenes in ../shared/data, read
repeatedly (there is no ScenarioNet writer). Timing is this process's CPU time on one core (workers=1), which a busy machine disturbs
less than wall time.
Writes benchmarks/results/readers.json and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from benchmarks.synthetic_exports import write_synthetic_exports
from data_prep.av2 import Av2Source
from data_prep.presets import sample_config
from data_prep.scenarionet import ScenarioNetSource
from data_prep.womd import WomdSource
from unitraj_awta.data.cache import CacheReader
from unitraj_awta.data.samples import SampleConfig, build_samples
from unitraj_awta.machine import cpu_name

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
# No UniTraj anchor here: these inputs (synthetic exports, the nuScenes-mini scenes) are not the ones
# UniTraj's figures were measured on. The same-input comparison is `benchmarks/bench_data.py`'s
# preprocessing rows (UniTraj's 61 nuScenes samples and the real WOMD scenario as ScenarioNet).
UNITRAJ_MS: dict[tuple[str, str], float] = {}


def _dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _time_source(source, cfg: SampleConfig, repeat: int = 1) -> tuple[float, float, int, int]:
    """(read seconds, build seconds, scenes, samples) over all work items."""
    read_s = build_s = 0.0
    scenes = samples = 0
    items = source.work_items()
    for _ in range(repeat):
        for item in items:
            t0 = time.process_time()
            got = list(source.read(item))
            read_s += time.process_time() - t0
            for scene in got:
                if not hasattr(scene, "positions"):
                    continue
                t0 = time.process_time()
                samples += len(build_samples(scene, cfg)[0])
                build_s += time.process_time() - t0
                scenes += 1
    return read_s, build_s, scenes, samples


def _cli_peak_rss(args: list[str]) -> tuple[float, float]:
    """Run `python -m data_prep ...` and return (wall seconds, peak RSS MB) of that child alone."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "data_prep", *args, "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    if status != 0:
        raise RuntimeError(f"data_prep {args} failed: {proc.stderr.read().decode()[-500:]}")
    return time.perf_counter() - t0, usage.ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=40)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_synthetic_exports(tmp, args.scenes)
        nus = tmp / "nuscenes"
        shutil.copytree(SHARED / "scenarionet" / "nuscenes_mini", nus)
        raw = {"av2": tmp / "av2_raw", "womd": tmp / "womd_raw", "scenarionet": nus}
        sources = {"av2": lambda: Av2Source(raw["av2"]), "womd": lambda: WomdSource(raw["womd"]),
                   "scenarionet": lambda: ScenarioNetSource(raw["scenarionet"])}
        for name, make in sources.items():
            for preset in ("wayformer", "mtr"):
                cfg = sample_config(preset, source=name)
                repeat = 10 if name == "scenarionet" else 1
                read_s, build_s, n_scenes, n_samples = _time_source(make(), cfg, repeat)
                out = tmp / f"cache_{name}_{preset}"
                wall, rss = _cli_peak_rss([name, "--input", str(raw[name]), "--output", str(out),
                                           "--preset", preset])
                cache_bytes = CacheReader(out).nbytes()
                total = read_s + build_s
                anchor = UNITRAJ_MS.get((name, preset))
                rows.append({
                    "source": name, "preset": preset, "scenes": n_scenes, "samples": n_samples,
                    "scenes_per_s_per_core": n_scenes / total, "samples_per_s_per_core": n_samples / total,
                    "ms_per_sample": 1000 * total / max(n_samples, 1), "read_ms_per_scene": 1000 * read_s / n_scenes,
                    "unitraj_ms_per_sample": anchor,
                    "speedup_vs_unitraj": anchor / (1000 * total / max(n_samples, 1)) if anchor else None,
                    "cli_wall_s": wall, "peak_rss_mb": rss,
                    "cache_over_raw": cache_bytes / _dir_bytes(raw[name]),
                })
    meta = {"machine": cpu_name(), "date": time.strftime("%Y-%m-%d"), "torch": torch.__version__,
            "scenes": args.scenes}
    Path("benchmarks/results").mkdir(parents=True, exist_ok=True)
    Path("benchmarks/results/readers.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print(f"machine: {meta['machine']}, {meta['date']}, {args.scenes} dense synthetic scenes")
    print("| source | preset | scenes/s/core | samples/s/core | ms/sample | UniTraj ms/sample | speed-up | "
          "peak RSS (MB) | cache / raw |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        anchor = f"{r['unitraj_ms_per_sample']:.1f}" if r["unitraj_ms_per_sample"] else "–"
        speed = f"{r['speedup_vs_unitraj']:.1f}x" if r["speedup_vs_unitraj"] else "–"
        print(f"| {r['source']} | {r['preset']} | {r['scenes_per_s_per_core']:.1f} | "
              f"{r['samples_per_s_per_core']:.0f} | {r['ms_per_sample']:.2f} | {anchor} | {speed} | "
              f"{r['peak_rss_mb']:.0f} | {r['cache_over_raw']:.2f} |")


if __name__ == "__main__":
    main()
