"""End to end on the real sample files: raw format -> reader -> pipeline -> cache.

The CLI exits 0 with bad records among good ones and lists each failure in the manifest; it exits
non-zero when the input is unusable; a run killed with SIGKILL resumes to the same bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from data_prep.pipeline import run_pipeline
from data_prep.tfrecord import read_record_at, write_records
from data_prep.womd import WomdSource
from data_prep.writers import write_womd_tfrecord
from tests.helpers.known_scenes import hand_made_scene
from unitraj_awta.data.cache import CacheReader
from unitraj_awta.data.samples import SampleConfig

DATA = Path("/work/shared/data")
AV2_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
WOMD_SAMPLE = DATA / "womd" / "motion_data_one_scenario.tfrecord"
NUSCENES = DATA / "scenarionet" / "nuscenes_mini"
ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "data_prep", *args, "--no-progress"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def _av2_input(root: Path) -> Path:
    """The sample scenario, one without its map JSON and one with a NaN position."""
    split = root / "av2"
    shutil.copytree(DATA / "av2" / AV2_ID, split / AV2_ID)
    src = split / AV2_ID / f"scenario_{AV2_ID}.parquet"
    no_map = split / "b-no-map"
    no_map.mkdir()
    shutil.copy(src, no_map / "scenario_b-no-map.parquet")
    nan = split / "c-nan"
    nan.mkdir()
    df = pd.read_parquet(src)
    df.loc[int(np.flatnonzero(df["track_id"] == "138951")[3]), "position_y"] = np.nan
    df.to_parquet(nan / "scenario_c-nan.parquet")
    shutil.copy(split / AV2_ID / f"log_map_archive_{AV2_ID}.json", nan / "log_map_archive_c-nan.json")
    return split


def _womd_input(root: Path) -> tuple[Path, list[int]]:
    """The sample record, a copy with one flipped payload byte, and a truncated copy."""
    good = read_record_at(WOMD_SAMPLE, 0)
    path = root / "womd" / "validation.tfrecord-00000-of-00001"
    path.parent.mkdir()
    offsets = write_records(path, [good, good, good])
    data = bytearray(path.read_bytes())
    data[offsets[1] + 12 + len(good) // 2] ^= 0x10
    path.write_bytes(bytes(data[:offsets[2] + 5000]))
    return path, offsets


def _scenarionet_input(root: Path) -> Path:
    """The nuScenes database plus a scenario with a NaN position, listed in summary and mapping."""
    db = root / "scenarionet"
    shutil.copytree(NUSCENES, db)
    name = "sd_nuscenes_v1.0-mini_scene-1094.pkl"
    with open(db / name, "rb") as f:
        sd = pickle.load(f)
    sd["tracks"]["ego"]["state"]["position"][50, 0] = np.nan
    with open(db / "sd_bad.pkl", "wb") as f:
        pickle.dump(sd, f)
    for meta in ("dataset_mapping.pkl", "dataset_summary.pkl"):
        with open(db / meta, "rb") as f:
            d = pickle.load(f)
        d["sd_bad.pkl"] = "" if meta == "dataset_mapping.pkl" else d[name]
        with open(db / meta, "wb") as f:
            pickle.dump(d, f)
    return db


def test_cli_on_real_samples_with_bad_records(tmp_path):
    av2_dir = _av2_input(tmp_path)
    womd_path, offsets = _womd_input(tmp_path)
    sn_dir = _scenarionet_input(tmp_path)
    runs = {"av2": av2_dir, "womd": womd_path, "scenarionet": sn_dir}
    expect = {  # scenes read, scenes failed, samples written (UniTraj window, vehicles); the nuScenes
        # scenes list no tracks to predict: UniTraj's whole-scene filter picks 10 (the window rule 14)
        "av2": (1, 2, 2), "womd": (1, 2, 2), "scenarionet": (2, 1, 10)}
    manifests = {}
    for source, inp in runs.items():
        out = tmp_path / f"cache_{source}"
        res = _cli(source, "--input", str(inp), "--output", str(out))
        assert res.returncode == 0, res.stderr
        assert json.loads(res.stdout)["scenes_failed"] == expect[source][1]
        m = json.loads((out / "manifest.json").read_text())
        manifests[source] = m
        c = m["counts"]
        assert (c["scenes_read"], c["scenes_failed"], c["samples_written"]) == expect[source], source
        assert m["source"] == source and m["complete"]
        assert len(CacheReader(out)) == expect[source][2]

    av2_fail = {Path(f["file"]).name: f for f in manifests["av2"]["failures"]}
    assert av2_fail["b-no-map"]["reason"].startswith("missing map JSON log_map_archive_b-no-map.json")
    assert "track '138951'" in av2_fail["c-nan"]["reason"] and "non-finite positions" in av2_fail["c-nan"]["reason"]
    womd_fail = manifests["womd"]["failures"]
    assert [(f["file"], f["record"]) for f in womd_fail] == [(str(womd_path), str(o)) for o in offsets[1:]]
    assert womd_fail[0]["reason"] == "CRC mismatch in payload"
    assert womd_fail[1]["reason"].startswith("truncated record")
    (sn_fail,) = manifests["scenarionet"]["failures"]
    assert sn_fail["record"] == "sd_bad.pkl" and "track 'ego'" in sn_fail["reason"]


@pytest.mark.parametrize("source", ["av2", "womd", "scenarionet"])
def test_cli_refuses_an_empty_input(tmp_path, source):
    empty = tmp_path / "empty"
    empty.mkdir()
    res = _cli(source, "--input", str(empty), "--output", str(tmp_path / "out"))
    assert res.returncode != 0 and str(empty) in res.stderr


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


# A pipeline run in a child process, slowed down per shard so the test can kill it mid-run.
_SLOW_RUN = """
import sys, time
import data_prep.pipeline as pl
from data_prep.womd import WomdSource
from unitraj_awta.data.samples import SampleConfig
real = pl.write_shard
def slow(*a, **k):
    time.sleep(0.3)
    return real(*a, **k)
pl.write_shard = slow
src = WomdSource(sys.argv[1]); src.items_per_shard = 4
pl.run_pipeline(src, sys.argv[2], SampleConfig(max_polylines=64), progress=False)
"""


@pytest.mark.slow
def test_kill_9_then_resume_gives_the_same_cache(tmp_path):
    path = tmp_path / "scenes.tfrecord"
    write_womd_tfrecord(path, [hand_made_scene(f"s{i:02d}") for i in range(40)])
    cfg = SampleConfig(max_polylines=64)
    src = WomdSource(path)
    src.items_per_shard = 4
    full = run_pipeline(src, tmp_path / "full", cfg, progress=False)
    assert full["counts"]["scenes_read"] == 40 and len(full["shards"]) == 10

    part = tmp_path / "part"
    child = subprocess.Popen([sys.executable, "-c", _SLOW_RUN, str(path), str(part)], cwd=ROOT,
                             start_new_session=True)
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            manifest = part / "manifest.json"
            if manifest.is_file() and len(json.loads(manifest.read_text())["shards"]) >= 3:
                break
            assert child.poll() is None, "the run ended before it could be killed"
            time.sleep(0.02)
        os.killpg(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    killed = json.loads((part / "manifest.json").read_text())
    assert not killed["complete"] and 3 <= len(killed["shards"]) < 10

    resumed = run_pipeline(src, part, cfg, progress=False)
    assert resumed["complete"] and resumed["counts"] == full["counts"]
    assert _digest(part) == _digest(tmp_path / "full")
