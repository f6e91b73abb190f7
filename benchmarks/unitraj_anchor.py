"""UniTraj's own preprocessing on a ScenarioNet database: CPU ms per sample, and reference samples.

    PY benchmarks/unitraj_anchor.py --unitraj UNITRAJ_CHECKOUT --db DB [--repeat 7] [--fixture OUT.npz]

Runs `unitraj/datasets/base_dataset.py`'s `BaseDataset.preprocess / process / postprocess` of a
vita-epfl/UniTraj checkout (dea7c74) with its `configs/config.yaml` + `method/wayformer.yaml` /
`method/MTR.yaml` (`remove_outliers=False`, without which that commit drops every scenario), one
scenario after the other, one thread, timing read + the three steps with the process's CPU time
(the figure of ../shared/data/README.md). Prints JSON {"wayformer": ms, "mtr": ms} (median of the
repeats). `--fixture` also writes the reference of tests/test_samples_unitraj.py: per sample its
track, future and map polyline / point counts at both sizes, and the tracks UniTraj's filter selects
when `tracks_to_predict` is deleted from the metadata.

PY must have numpy, torch, scipy, h5py, omegaconf and `metadrive-simulator` (installed with
`--no-deps`: its package `__init__` needs pygame / panda3d, so only its `type` and
`scenario_description` modules are loaded here). scenarionet is not on PyPI: its two readers
UniTraj calls (`read_dataset_summary`, `read_scenario`) are written out below. Never imported by
the package or the tests; run it in a scratch environment.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import pickle
import shutil
import statistics
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np


def _shim_imports(unitraj: Path) -> None:
    spec = importlib.util.find_spec("metadrive")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("metadrive-simulator is not installed (pip install --no-deps metadrive-simulator)")
    root = list(spec.submodule_search_locations)[0]
    for name in ("metadrive", "metadrive.utils"):  # bypass the package __init__ files (pygame, panda3d)
        mod = types.ModuleType(name)
        mod.__path__ = [os.path.join(root, *name.split(".")[1:])]
        sys.modules[name] = mod
    from metadrive.scenario.scenario_description import ScenarioDescription

    def read_dataset_summary(path):
        with open(os.path.join(path, "dataset_summary.pkl"), "rb") as f:
            summary = pickle.load(f)
        with open(os.path.join(path, "dataset_mapping.pkl"), "rb") as f:
            mapping = pickle.load(f)
        return summary, list(summary.keys()), mapping

    def read_scenario(path, mapping, name):
        with open(os.path.join(path, mapping[name], name), "rb") as f:
            return ScenarioDescription(pickle.load(f))

    sn = types.ModuleType("scenarionet")
    sn.__path__ = []
    cu = types.ModuleType("scenarionet.common_utils")
    cu.read_dataset_summary, cu.read_scenario = read_dataset_summary, read_scenario
    sys.modules.update({"scenarionet": sn, "scenarionet.common_utils": cu})
    sys.path.insert(0, str(unitraj))
    pkg = types.ModuleType("unitraj.datasets")  # skip datasets/__init__ (it imports every model's dataset)
    pkg.__path__ = [str(unitraj / "unitraj" / "datasets")]
    sys.modules["unitraj.datasets"] = pkg


def _dataset(unitraj: Path, method: str):
    from omegaconf import OmegaConf
    from unitraj.datasets.base_dataset import BaseDataset

    cfg = OmegaConf.load(unitraj / "unitraj" / "configs" / "config.yaml")
    cfg.method = OmegaConf.load(unitraj / "unitraj" / "configs" / "method" / f"{method}.yaml")
    OmegaConf.set_struct(cfg, False)
    cfg = OmegaConf.merge(cfg, cfg.method)
    cfg.remove_outliers = False
    ds = BaseDataset.__new__(BaseDataset)  # no load_data: its multiprocess cache writer is not timed
    ds.config, ds.starting_frame = cfg, 0
    return ds


def run(unitraj: Path, db: str, method: str, repeat: int) -> tuple[list[dict], list[float]]:
    from scenarionet.common_utils import read_dataset_summary, read_scenario

    ds = _dataset(unitraj, method)
    _, names, mapping = read_dataset_summary(db)
    names = sorted(names)
    out, times = [], []
    for rep in range(repeat):
        cpu, n = 0.0, 0
        for name in names:
            t0 = time.process_time()
            try:  # as UniTraj's process_data_chunk: a scenario that raises is skipped
                got = ds.postprocess(ds.process(ds.preprocess(read_scenario(db, mapping, name))) or [])
            except Exception as e:  # noqa: BLE001
                print(f"Warning: {e!r} in {name}", file=sys.stderr)
                got = []
            cpu += time.process_time() - t0
            n += len(got)
            for s in got if rep == 0 else ():
                mask = s["map_polylines_mask"]
                out.append({"file": name, "scenario_id": str(s["scenario_id"]), "track_id": str(s["center_objects_id"]),
                            "future": s["center_gt_trajs"][:, :2], "future_mask": s["center_gt_trajs_mask"].astype(bool),
                            "polylines": int((mask.sum(-1) > 0).sum()), "points": int(mask.sum())})
        times.append(1000.0 * cpu / max(n, 1))
    return out, times


def copy_without_tracks_to_predict(db: str | Path, dst: Path) -> tuple[int, int]:
    """Copy a ScenarioNet database to `dst` with every scenario's ``tracks_to_predict`` list removed (so
    that a reader falls back to its whole-scene agent filter); returns (scenario files, lists removed)."""
    shutil.copytree(db, dst)
    files = removed = 0
    for path in dst.rglob("sd_*.pkl"):
        path.chmod(0o644)
        with open(path, "rb") as f:
            sd = pickle.load(f)
        files += 1
        removed += sd["metadata"].pop("tracks_to_predict", None) is not None
        with open(path, "wb") as f:
            pickle.dump(sd, f)
    return files, removed


def _without_tracks_to_predict(db: str, tmp: Path) -> str:
    dst = tmp / "no_ttp"
    copy_without_tracks_to_predict(db, dst)
    return str(dst)


def write_fixture(unitraj: Path, db: str, out: str) -> None:
    way = sorted(run(unitraj, db, "wayformer", 1)[0], key=lambda x: x["file"])
    mtr = {x["file"]: x for x in run(unitraj, db, "MTR", 1)[0]}
    with tempfile.TemporaryDirectory() as tmp:
        filt = run(unitraj, _without_tracks_to_predict(db, Path(tmp)), "wayformer", 1)[0]
    filt.sort(key=lambda x: (x["file"], x["track_id"]))
    np.savez_compressed(
        out, scenario_file=np.array([x["file"] for x in way]), scenario_id=np.array([x["scenario_id"] for x in way]),
        track_id=np.array([x["track_id"] for x in way]), future=np.stack([x["future"] for x in way]).astype(np.float32),
        future_mask=np.stack([x["future_mask"] for x in way]),
        polylines_wayformer=np.array([x["polylines"] for x in way], np.int32),
        polylines_mtr=np.array([mtr[x["file"]]["polylines"] for x in way], np.int32),
        points_wayformer=np.array([x["points"] for x in way], np.int32),
        points_mtr=np.array([mtr[x["file"]]["points"] for x in way], np.int32),
        filter_file=np.array([x["file"] for x in filt]), filter_track_id=np.array([x["track_id"] for x in filt]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--unitraj", type=Path, required=True, help="a vita-epfl/UniTraj checkout (dea7c74)")
    ap.add_argument("--db", required=True, help="a ScenarioNet database folder")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--fixture", help="also write the reference samples to this .npz")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    _shim_imports(args.unitraj)
    if args.fixture:
        write_fixture(args.unitraj, args.db, args.fixture)
    res = {}
    for key, method in (("wayformer", "wayformer"), ("mtr", "MTR")):
        samples, times = run(args.unitraj, args.db, method, args.repeat)
        res[key] = {"ms_per_sample": statistics.median(times), "samples": len(samples), "runs": times}
    print(json.dumps(res))


if __name__ == "__main__":
    main()
