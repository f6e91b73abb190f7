"""Preprocessing across machines (data_prep/cluster.py): submitit's LocalExecutor runs the array as
separate processes standing in for machines; the output must be byte-identical to a one-machine run,
resumable by resubmitting, and finalizable on its own."""

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from data_prep.cluster import assign, run_distributed
from data_prep.pipeline import run_pipeline
from data_prep.synthetic import SyntheticSource
from unitraj_awta.data.cache import CacheReader
from unitraj_awta.data.samples import SampleConfig

CFG = SampleConfig(max_agents=8, max_polylines=32, max_points=20)


def _source() -> SyntheticSource:
    src = SyntheticSource(7, seed=5)
    src.items_per_shard = 1  # 7 shards over 3 tasks: 3 + 2 + 2
    return src


def _digest(root: Path) -> dict[str, str]:
    # no timing fields exist in a cache (job.json, manifest, reports hold counts only): compare every file
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_assignment_is_shard_mod_tasks():
    assert assign(7, 3) == [[0, 3, 6], [1, 4], [2, 5]]
    assert assign(2, 4) == [[0], [1], [], []]
    with pytest.raises(ValueError, match="--tasks"):
        assign(3, 0)


def test_local_array_is_byte_identical_to_one_machine_and_resumes(tmp_path):
    one = run_pipeline(_source(), tmp_path / "one", CFG, progress=False)
    got = run_distributed(_source(), tmp_path / "many", CFG, tasks=3, cluster="local", log_dir=tmp_path / "logs")
    assert got["submitted"] == [0, 1, 2] and len(set(got["job_ids"])) == 3  # three processes (local job id = pid)
    assert got["manifest"] == one and one["complete"] and len(one["shards"]) == 7
    reference = _digest(tmp_path / "one")
    assert _digest(tmp_path / "many") == reference and len(reference) > 7 * 30
    assert not (tmp_path / "many.submitit").exists()  # logs where asked, never inside the output
    # three tasks, three processes, one log each
    logs = sorted((tmp_path / "logs").glob("*_log.out"))
    assert len(logs) == 3

    # a lost shard and an unfinished one (no report): the resubmitted array redoes only those
    many = tmp_path / "many"
    shutil.rmtree(many / "shard_00004")
    (many / "shard_00002" / "report.json").unlink()
    (many / "manifest.json").unlink()
    untouched = (many / "shard_00000" / "report.json").stat().st_mtime_ns
    again = run_distributed(_source(), many, CFG, tasks=3, cluster="local", log_dir=tmp_path / "logs2")
    assert again["submitted"] == [1, 2]  # shard 4 -> task 1, shard 2 -> task 2; task 0 has nothing to do
    assert _digest(many) == reference
    assert (many / "shard_00000" / "report.json").stat().st_mtime_ns == untouched
    # nothing left to do: nothing is submitted, the manifest is rewritten the same
    assert run_distributed(_source(), many, CFG, tasks=3, cluster="local",
                           log_dir=tmp_path / "logs3")["submitted"] == []
    assert _digest(many) == reference
    reader = CacheReader(many, CFG)
    np.testing.assert_array_equal(reader[len(reader) - 1].agent_states,
                                  CacheReader(tmp_path / "one")[len(reader) - 1].agent_states)


def test_cli_local_cluster_and_finalize(tmp_path):
    base = [sys.executable, "-m", "data_prep", "synthetic", "--num-scenes", "3", "--seed", "2", "--no-progress",
            "--set", "max_polylines=32"]
    one = subprocess.run(base + ["--output", str(tmp_path / "one")], capture_output=True, text=True)
    many = subprocess.run(base + ["--output", str(tmp_path / "many"), "--cluster", "local", "--tasks", "2"],
                          capture_output=True, text=True)
    assert one.returncode == 0 and many.returncode == 0, many.stderr
    assert json.loads(many.stdout)["complete"] is True
    assert _digest(tmp_path / "one") == _digest(tmp_path / "many")
    # finalize alone rebuilds the very same manifest; with a shard missing it says which and fails
    manifest = (tmp_path / "many" / "manifest.json").read_bytes()
    (tmp_path / "many" / "manifest.json").unlink()
    fin = [sys.executable, "-m", "data_prep", "finalize", "--output", str(tmp_path / "many")]
    assert subprocess.run(fin, capture_output=True, text=True).returncode == 0
    assert (tmp_path / "many" / "manifest.json").read_bytes() == manifest
    shutil.rmtree(tmp_path / "many" / "shard_00000")
    res = subprocess.run(fin, capture_output=True, text=True)
    assert res.returncode == 1 and "shard_00000" in res.stderr
    assert json.loads((tmp_path / "many" / "manifest.json").read_text())["complete"] is False
    bad = subprocess.run(base + ["--output", str(tmp_path / "x"), "--cluster", "local"], capture_output=True,
                         text=True)
    assert bad.returncode == 2 and "--tasks" in bad.stderr
