"""The compressed cache columns (schema 3): bit-exact round trip of any value, block access, sizes."""

import json
from pathlib import Path

import numpy as np
import pytest

from data_prep.av2 import Av2Source
from data_prep.pipeline import run_pipeline
from data_prep.presets import sample_config
from data_prep.synthetic import SyntheticSource
from unitraj_awta.data import cache, cache_columns
from unitraj_awta.data.cache import CacheError, CacheReader
from unitraj_awta.data.cache_columns import read_column, rewrite_column
from unitraj_awta.data.samples import SampleConfig

AV2 = Path("/work/shared/data/av2")


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int8, np.int16, np.int32, np.int64, bool])
@pytest.mark.parametrize("delta", [False, True])
def test_blocks_round_trip_bit_exact(dtype, delta):
    rng = np.random.default_rng(1)
    if np.dtype(dtype).kind == "f":
        a = (rng.normal(size=(50, 7, 3)) * 10.0 ** rng.integers(-30, 30, (50, 7, 3))).astype(dtype)
        a.flat[:6] = [np.nan, np.inf, -np.inf, -0.0, np.finfo(dtype).max, np.finfo(dtype).tiny]
    elif dtype is bool:
        a = rng.random((50, 7, 3)) < 0.3
    else:
        info = np.iinfo(dtype)
        a = rng.integers(info.min, info.max, (50, 7, 3), dtype=dtype, endpoint=True)
    got = cache_columns.decode_block(cache_columns.encode_block(a, delta), a.dtype, a.shape[1:], a.shape[0], delta)
    assert got.dtype == a.dtype and got.shape == a.shape
    assert got.tobytes() == a.tobytes()  # bits, not values: NaN payloads and -0.0 survive too
    empty = cache_columns.decode_block(cache_columns.encode_block(a[:0], delta), a.dtype, a.shape[1:], 0, delta)
    assert empty.shape == (0, 7, 3)


def test_column_rows_across_blocks_and_rewrite(tmp_path):
    a = np.arange(40 * 3, dtype=np.float32).reshape(40, 3) * 0.37
    spec = cache_columns.write_zcolumn(tmp_path, "seg_points", a, np.array([0, 5, 5, 17, 40]), True)  # one block empty
    (tmp_path / cache_columns.COLUMNS).write_text(json.dumps({"seg_points": spec}))
    col = cache_columns.ZColumn(tmp_path, "seg_points", spec)
    for r0, r1 in [(0, 5), (5, 17), (3, 30), (0, 40), (39, 40), (7, 7)]:
        np.testing.assert_array_equal(col.rows(r0, r1), a[r0:r1])
    b = a.copy()
    b[20, 1] = 1e30
    rewrite_column(tmp_path, "seg_points", b)
    np.testing.assert_array_equal(read_column(tmp_path, "seg_points"), b)
    assert (np.load(tmp_path / "seg_points.zidx.npy")[:, 0] == [0, 5, 5, 17, 40]).all()  # same blocks


def test_shard_layout_compresses_the_bulky_columns(tmp_path):
    run_pipeline(SyntheticSource(3, dense=True), tmp_path, sample_config("wayformer"), progress=False)
    shard = tmp_path / "shard_00000"
    spec = json.loads((shard / cache_columns.COLUMNS).read_text())
    assert set(spec) == set(cache._Z_PER_SAMPLE) | set(cache._Z_PER_SCENE) | set(cache._Z_WHOLE)
    assert not (shard / "agent_states.npy").exists() and (shard / "origin.npy").exists()
    assert not list(shard.glob("*.pkl"))
    reader = CacheReader(tmp_path)
    plain = sum(read_column(shard, p.name.split(".")[0]).nbytes for p in shard.glob("*.npy")
                if not p.name.endswith(".zidx.npy"))
    assert reader.nbytes() < 0.45 * plain  # what schema 2 stored: the same arrays uncompressed


def test_old_schema_cache_gets_the_clear_error(tmp_path):
    run_pipeline(SyntheticSource(2), tmp_path, SampleConfig(max_polylines=64), progress=False)
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["schema_version"] == cache.SCHEMA_VERSION == 3
    m["schema_version"] = 2
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(CacheError, match="'schema_version': cache has 2, this code reads 3; rebuild the cache"):
        CacheReader(tmp_path)
    job = json.loads((tmp_path / "job.json").read_text())
    job["schema_version"] = 2
    (tmp_path / "job.json").write_text(json.dumps(job))
    with pytest.raises(CacheError, match="'schema_version': cache has 2, this run asks for 3.*--overwrite"):
        run_pipeline(SyntheticSource(2), tmp_path, SampleConfig(max_polylines=64), progress=False)


@pytest.mark.skipif(not AV2.is_dir(), reason="shared AV2 sample missing")
@pytest.mark.parametrize("preset", ["wayformer", "mtr"])
def test_real_av2_cache_is_at_most_half_the_raw_bytes(tmp_path, preset):
    run_pipeline(Av2Source(AV2), tmp_path, sample_config(preset), progress=False)
    raw = sum(p.stat().st_size for p in AV2.rglob("*") if p.is_file())
    assert CacheReader(tmp_path).nbytes() <= 0.5 * raw


def test_performance_report_judges_the_cache_rows(tmp_path):
    from benchmarks import performance_report

    rows = [{"kind": "size", "input": "av2 (real sample)", "preset": "wayformer", "cache_over_raw": 0.4},
            {"kind": "size", "input": "av2 (real sample)", "preset": "mtr", "cache_over_raw": 0.6},
            {"kind": "reads", "preset": "wayformer", "reads_over_cpu_step": 62.0}]
    (tmp_path / "cache.json").write_text(json.dumps({"meta": {"machine": "cpu-x", "date": "d"}, "rows": rows}))
    lines = performance_report.build(tmp_path).splitlines()
    row = {m: next(ln for ln in lines if m in ln) for m in (
        "av2 (real sample) cache / raw bytes, wayformer", "av2 (real sample) cache / raw bytes, mtr",
        "training-step consumption, wayformer", "training-step consumption, mtr")}
    assert "0.4 x raw" in row["av2 (real sample) cache / raw bytes, wayformer"] and "**yes**" in row[
        "av2 (real sample) cache / raw bytes, wayformer"]
    assert "**no**" in row["av2 (real sample) cache / raw bytes, mtr"]
    assert "62 x" in row["training-step consumption, wayformer"] and "**yes**" in row[
        "training-step consumption, wayformer"]
    assert "no row" in row["training-step consumption, mtr"]
