"""Cache round trip, determinism, refusal of a mismatched cache, atomic shards and resume."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from data_prep.pipeline import run_pipeline
from data_prep.synthetic import SyntheticSource, generate_scene
from unitraj_awta.data.cache import CacheError, CacheReader
from unitraj_awta.data.samples import SampleConfig, build_samples

CFG = SampleConfig(max_agents=16, max_polylines=64, max_points=20)


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_round_trip_equals_built_samples(tmp_path):
    src = SyntheticSource(6, seed=3)
    src.items_per_shard = 4
    manifest = run_pipeline(src, tmp_path / "c", CFG, progress=False)
    expected = []
    for i in range(6):
        expected += build_samples(generate_scene(np.random.default_rng([3, i]), i, seed=3), CFG)[0]
    reader = CacheReader(tmp_path / "c", CFG)
    assert len(reader) == len(expected) == manifest["counts"]["samples_written"] > 0
    assert [s["name"] for s in manifest["shards"]] == ["shard_00000", "shard_00001"]
    for i, want in enumerate(expected):
        got = reader[i]
        for field in ("agent_states", "agent_valid", "agent_type", "agent_is_sdc", "agent_future",
                      "agent_future_valid", "map_points", "map_offsets", "map_types", "origin"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field), err_msg=field)
        assert (got.scenario_id, got.track_id, got.mode_label) == (want.scenario_id, want.track_id, want.mode_label)
    np.testing.assert_array_equal(reader.column("target"), np.stack([s.target for s in expected]))
    with pytest.raises(IndexError):
        reader[len(expected)]


def test_mismatched_config_or_schema_is_refused(tmp_path):
    run_pipeline(SyntheticSource(2), tmp_path, CFG, progress=False)
    other = SampleConfig(**{**CFG.to_dict(), "max_agents": 8, "center_offset": (30.0, 0.0)})
    with pytest.raises(CacheError, match="'max_agents': cache has 16, config asks for 8"):
        CacheReader(tmp_path, other)
    m = json.loads((tmp_path / "manifest.json").read_text())
    m["schema_version"] = 0
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(CacheError, match="schema_version"):
        CacheReader(tmp_path)
    with pytest.raises(CacheError, match="no manifest.json"):
        CacheReader(tmp_path / "nope")


def test_cli_twice_gives_identical_files(tmp_path):
    cmd = [sys.executable, "-m", "data_prep", "synthetic", "--num-scenes", "70", "--seed", "0",
           "--no-progress", "--set", "max_polylines=64"]
    for out in ("a", "b"):
        res = subprocess.run(cmd + ["--output", str(tmp_path / out)], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["samples_written"] > 70
    da, db = _digest(tmp_path / "a"), _digest(tmp_path / "b")
    assert da == db and len(da) > 20


def test_resume_after_interruption_is_identical(tmp_path):
    src = SyntheticSource(12, seed=1)
    src.items_per_shard = 3
    run_pipeline(src, tmp_path / "full", CFG, progress=False)
    run_pipeline(src, tmp_path / "part", CFG, progress=False, workers=2)
    # simulate a kill: one shard half-written under its temporary name, one finished shard lost
    part = tmp_path / "part"
    import shutil
    shutil.rmtree(part / "shard_00002")
    (part / "shard_00003" / "report.json").unlink()  # unfinished: no report
    (part / "shard_00001.tmp-999").mkdir()
    (part / "shard_00001.tmp-999" / "target.npy").write_bytes(b"garbage")
    m = json.loads((part / "manifest.json").read_text())
    m["complete"] = False
    (part / "manifest.json").write_text(json.dumps(m))
    run_pipeline(src, part, CFG, progress=False)
    assert _digest(tmp_path / "full") == _digest(part)


def test_source_rejects_bad_arguments():
    with pytest.raises(ValueError, match="num-scenes"):
        SyntheticSource(0)


def test_cache_is_much_smaller_than_padded_unitraj(tmp_path):
    run_pipeline(SyntheticSource(8, dense=True), tmp_path, SampleConfig(), progress=False)
    reader = CacheReader(tmp_path)
    per_sample = reader.nbytes() / len(reader)
    assert per_sample < 0.2 * 1.51e6  # UniTraj pads each Wayformer-size sample to 1.51 MB
