"""Issue 14, preprocessing resume and config: a rerun into an existing cache resumes only the very
same job (D1), the job and each shard record what they were built with (D2), workers die with their
parent (D5), a full disk is a clear error that leaves nothing half-written (D12), and a refused
preset names the differing key (D25)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from data_prep.pipeline import JOB, run_pipeline
from data_prep.source import Failure, SceneSource
from data_prep.synthetic import SyntheticSource
from tests.helpers.real_data_copies import REPO, WOMD, cli, digest, manifest, np_save_failing_after
from unitraj_awta.data.cache import CacheError, CacheReader
from unitraj_awta.data.samples import SampleConfig

CFG = SampleConfig(max_polylines=64)


def synthetic(n: int, seed: int = 1, per_shard: int = 2) -> SyntheticSource:
    src = SyntheticSource(n, seed=seed)
    src.items_per_shard = per_shard
    return src


# --------------------------------------------------------------------------------------- D1

def test_d1_other_seed_is_refused_naming_it_and_overwrite_rebuilds(tmp_path):
    run_pipeline(synthetic(4, seed=1), tmp_path / "c", CFG, progress=False)
    before = digest(tmp_path / "c")
    with pytest.raises(CacheError, match=r"source setting 'seed': cache has 1, this run asks for 2.*--overwrite"):
        run_pipeline(synthetic(4, seed=2), tmp_path / "c", CFG, progress=False)
    assert digest(tmp_path / "c") == before  # nothing touched
    (tmp_path / "c" / "notes.txt").write_text("the user's own file")
    run_pipeline(synthetic(4, seed=2), tmp_path / "c", CFG, progress=False, overwrite=True)
    assert (tmp_path / "c" / "notes.txt").read_text() == "the user's own file"  # only our files go
    (tmp_path / "c" / "notes.txt").unlink()
    run_pipeline(synthetic(4, seed=2), tmp_path / "fresh", CFG, progress=False)
    assert digest(tmp_path / "c") == digest(tmp_path / "fresh")


@pytest.mark.parametrize("first, second, key", [(4, 6, "num_scenes"), (6, 4, "num_scenes")])
def test_d1_other_num_scenes_is_refused(tmp_path, first, second, key):
    run_pipeline(synthetic(first), tmp_path, CFG, progress=False)
    with pytest.raises(CacheError, match=f"source setting '{key}': cache has {first}, this run asks for {second}"):
        run_pipeline(synthetic(second), tmp_path, CFG, progress=False)
    m = manifest(tmp_path)
    assert m["counts"]["work_items"] == first and m["complete"]


def test_d1_other_limit_is_refused(tmp_path):
    run_pipeline(synthetic(6), tmp_path, CFG, progress=False, limit=4)
    with pytest.raises(CacheError, match=r"'limit': cache has 4, this run asks for None"):
        run_pipeline(synthetic(6), tmp_path, CFG, progress=False)


def test_d1_womd_other_input_file_is_refused_by_the_cli(tmp_path):
    for name in ("a.tfrecord", "b.tfrecord"):
        shutil.copy(WOMD, tmp_path / name)
    out = tmp_path / "cache"
    assert cli("womd", "--input", str(tmp_path / "a.tfrecord"), "--output", str(out)).returncode == 0
    res = cli("womd", "--input", str(tmp_path / "b.tfrecord"), "--output", str(out))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "source setting 'input'" in res.stderr and "b.tfrecord" in res.stderr and "--overwrite" in res.stderr
    assert manifest(out)["source_settings"]["input"].endswith("a.tfrecord")
    res = cli("womd", "--input", str(tmp_path / "b.tfrecord"), "--output", str(out), "--overwrite")
    assert res.returncode == 0, res.stderr
    assert manifest(out)["source_settings"]["input"].endswith("b.tfrecord")
    assert json.loads((out / "shard_00000" / "report.json").read_text())["work_items"] == [
        f"{tmp_path / 'b.tfrecord'}#0"]


def test_d1_changed_work_items_of_the_same_input_are_refused(tmp_path):
    """Same --input (a folder), but the folder gained a file: shard 0 no longer holds this run's items."""
    raw = tmp_path / "raw"
    raw.mkdir()
    shutil.copy(WOMD, raw / "a.tfrecord")
    out = tmp_path / "cache"
    assert cli("womd", "--input", str(raw), "--output", str(out)).returncode == 0
    shutil.copy(WOMD, raw / "b.tfrecord")
    res = cli("womd", "--input", str(raw), "--output", str(out))
    assert res.returncode == 2
    assert "shard_00000 was written from other work items" in res.stderr and "input changed" in res.stderr


def test_d1_same_job_still_resumes_exactly(tmp_path):
    src = synthetic(6)
    run_pipeline(src, tmp_path / "full", CFG, progress=False)
    run_pipeline(src, tmp_path / "part", CFG, progress=False)
    shutil.rmtree(tmp_path / "part" / "shard_00001")
    run_pipeline(src, tmp_path / "part", CFG, progress=False)
    assert digest(tmp_path / "full") == digest(tmp_path / "part")


# --------------------------------------------------------------------------------------- D2

class _JobFileProbe(SceneSource):
    """Reports, from inside the worker, whether the job file existed when the first item was read."""

    name = "probe"
    items_per_shard = 1

    def __init__(self, out: Path):
        self.out = str(out)

    def work_items(self) -> list[str]:
        return ["0", "1"]

    def read(self, item: str):
        yield Failure("probe", item, f"job file present: {os.path.isfile(os.path.join(self.out, JOB))}")


def test_d2_job_is_recorded_before_the_first_worker_starts(tmp_path):
    m = run_pipeline(_JobFileProbe(tmp_path), tmp_path, CFG, progress=False, workers=2)
    assert [f["reason"] for f in m["failures"]] == ["job file present: True"] * 2
    job = json.loads((tmp_path / JOB).read_text())
    assert job["sample_config"] == CFG.to_dict() and job["source"] == "probe"


def test_d2_each_shard_carries_its_config_and_work_items(tmp_path):
    run_pipeline(synthetic(5), tmp_path, CFG, progress=False)
    reports = [json.loads((tmp_path / f"shard_{k:05d}" / "report.json").read_text()) for k in range(3)]
    assert [r["work_items"] for r in reports] == [["0", "1"], ["2", "3"], ["4"]]
    assert all(r["sample_config"] == CFG.to_dict() for r in reports)


def test_d2_shards_without_a_manifest_are_not_adopted_by_another_preset(tmp_path):
    """The parent was killed before any manifest; its orphan workers finished shards. A rerun with the
    mtr preset must not write a manifest saying max_points 20 over shards of 30-point segments."""
    way = SampleConfig(max_polylines=64, max_points=30)
    run_pipeline(synthetic(4), tmp_path, way, progress=False)
    (tmp_path / "manifest.json").unlink()
    mtr = SampleConfig(max_agents=64, max_polylines=64, max_points=20)
    with pytest.raises(CacheError, match="key 'max_agents': cache has 32, config asks for 64"):
        run_pipeline(synthetic(4), tmp_path, mtr, progress=False)
    assert not (tmp_path / "manifest.json").exists()


def test_d2_shards_without_a_job_record_are_refused(tmp_path):
    run_pipeline(synthetic(4), tmp_path, CFG, progress=False)
    (tmp_path / JOB).unlink()
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(CacheError, match="no job.json"):
        run_pipeline(synthetic(4), tmp_path, CFG, progress=False)


def test_d2_reader_refuses_a_shard_written_with_another_config(tmp_path):
    run_pipeline(synthetic(4), tmp_path, CFG, progress=False)
    path = tmp_path / "shard_00001" / "report.json"
    report = json.loads(path.read_text())
    report["sample_config"]["max_points"] = 20
    path.write_text(json.dumps(report))
    with pytest.raises(CacheError, match=r"shard_00001: written with another sample config.*'max_points'"):
        CacheReader(tmp_path)


# --------------------------------------------------------------------------------------- D5

_SLOW_JOB = textwrap.dedent("""
    import sys, time
    from data_prep.pipeline import run_pipeline
    from data_prep.source import Failure, SceneSource
    from unitraj_awta.data.samples import SampleConfig

    class Slow(SceneSource):
        name = "slow"
        items_per_shard = 1
        def work_items(self):
            return [str(i) for i in range(4)]
        def read(self, item):
            time.sleep(120)
            yield Failure("slow", item, "slept")

    run_pipeline(Slow(), sys.argv[1], SampleConfig(), workers=2, progress=False)
""")


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_d5_workers_exit_when_the_parent_is_killed(tmp_path):
    script = tmp_path / "slow_job.py"
    script.write_text(_SLOW_JOB)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path / "out")], cwd=REPO,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while len(workers) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
            workers = _children(proc.pid)
        assert len(workers) >= 2, "the workers never started"
        time.sleep(1.0)  # let them get into their sleeping read()
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 15
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [w for w in workers if _alive(w)], "orphan workers still running after the parent died"
    finally:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)


# -------------------------------------------------------------------------------------- D12

def test_d12_disk_full_is_a_clear_error_and_leaves_no_tmp(tmp_path, monkeypatch):
    import unitraj_awta.data.cache as cache

    src = synthetic(6)
    # shard 0 fits, shard 1 hits a full disk in the middle of its files (a shard makes 38 saves:
    # 28 columns, 10 of them compressed into 2 files each)
    monkeypatch.setattr(cache.np, "save", np_save_failing_after(len(cache._FIXED) + 32))
    with pytest.raises(CacheError, match=r"shard_00001: cannot write the shard: No space left on device"):
        run_pipeline(src, tmp_path, CFG, progress=False)
    assert not list(tmp_path.glob("*.tmp-*")), "half-written shard left behind"
    assert (tmp_path / "shard_00000" / "report.json").is_file() and not (tmp_path / "shard_00001").exists()
    monkeypatch.undo()
    run_pipeline(src, tmp_path, CFG, progress=False)  # the same job resumes once there is room
    assert manifest(tmp_path)["complete"]


def test_d12_disk_full_through_the_cli_names_the_output(tmp_path, monkeypatch, capsys):
    import unitraj_awta.data.cache as cache
    from data_prep.__main__ import main

    monkeypatch.setattr(cache.np, "save", np_save_failing_after(3))
    rc = main(["synthetic", "--num-scenes", "3", "--output", str(tmp_path / "out"), "--no-progress",
               "--set", "max_polylines=64"])
    err = capsys.readouterr().err
    assert rc == 2 and f"{tmp_path / 'out' / 'shard_00000'}: cannot write the shard" in err
    assert "No space left on device" in err and not list((tmp_path / "out").glob("*.tmp-*"))


# -------------------------------------------------------------------------------------- D25

def test_d25_refusing_another_preset_names_the_key(tmp_path):
    out = tmp_path / "c"
    base = ["synthetic", "--num-scenes", "2", "--output", str(out), "--set", "max_polylines=64"]
    assert cli(*base).returncode == 0
    res = cli(*base, "--preset", "mtr")
    assert res.returncode == 2
    # the first key that differs between the presets is named with both values
    named = re.search(r"key '(\w+)': cache has (\S+), config asks for (\S+)", res.stderr)
    assert named, res.stderr
    assert named.group(1) in {"max_agents", "map_selection", "max_polylines", "max_points"}
    assert named.group(2) != named.group(3)
