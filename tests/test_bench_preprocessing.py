"""The preprocessing rows of `benchmarks/bench_data.py` reach the performance report with their anchor."""

from __future__ import annotations

import json

from benchmarks import performance_report


def test_report_judges_preprocessing_against_the_same_input(tmp_path):
    rows = [{"preset": "wayformer", "vs_unitraj": 0.1},  # a cache row first: the report must not take it
            {"input": "nuscenes61", "preset": "wayformer", "speedup_vs_unitraj": 6.2},
            {"input": "nuscenes61", "preset": "mtr", "speedup_vs_unitraj": 4.7},
            {"input": "womd_scenarionet", "preset": "wayformer", "speedup_vs_unitraj": 5.4}]
    (tmp_path / "data.json").write_text(json.dumps({"meta": {"machine": "cpu-x", "date": "d"}, "rows": rows}))
    lines = [ln for ln in performance_report.build(tmp_path).splitlines() if ln.startswith("| preprocessing")]
    way = next(ln for ln in lines if "61 nuScenes samples, wayformer" in ln)
    mtr = next(ln for ln in lines if "61 nuScenes samples, mtr" in ln)
    womd_mtr = next(ln for ln in lines if "WOMD scenario as ScenarioNet, mtr" in ln)
    assert "6.2 x faster" in way and "**yes**" in way
    assert "4.7 x faster" in mtr and "**no**" in mtr
    assert "no row" in womd_mtr


def test_loader_table_reads_the_cache_rows_not_the_preprocessing_rows(tmp_path):
    rows = [{"preset": "mtr", "read_samples_per_s_0w": 400.0, "read_samples_per_s_2w": 500.0},
            {"input": "nuscenes61", "preset": "mtr", "speedup_vs_unitraj": 9.0}]
    (tmp_path / "data.json").write_text(json.dumps({"meta": {"machine": "cpu-x", "date": "d"}, "rows": rows}))
    (tmp_path / "models.json").write_text(json.dumps({"rows": [{"config": "mtr", "batch": 32, "step_s": 8.0}]}))
    text = performance_report.build(tmp_path)
    assert "| mtr step, CPU (32 / 8.00 s) | 4.0 | 400 (100.0x) | 500 (125.0x) |" in text


def test_refreshing_one_part_of_data_json_keeps_the_other_with_its_date():
    from benchmarks.bench_data import merge_results

    old = {"meta": {"machine": "cpu-old", "date": "2026-01-01"},
           "rows": [{"preset": "wayformer", "read_samples_per_s_0w": 1.0},
                    {"input": "nuscenes61", "preset": "wayformer", "speedup_vs_unitraj": 7.0}]}
    meta = {"machine": "cpu-new", "date": "2026-02-02"}
    cache = [{"preset": "wayformer", "read_samples_per_s_0w": 2.0}]
    pre = [{"input": "nuscenes61", "preset": "wayformer", "speedup_vs_unitraj": 8.0}]
    fresh = merge_results(old, meta, cache, [], "preprocessing")  # --only-cache
    assert fresh["rows"] == cache + old["rows"][1:]
    assert fresh["meta"]["date"] == "2026-02-02 (preprocessing rows 2026-01-01)"
    assert fresh["meta"]["part_dates"] == {"cache": "2026-02-02", "preprocessing": "2026-01-01"}
    again = merge_results(fresh, {"machine": "m", "date": "2026-03-03"}, [], pre, "cache")  # --only-preprocessing
    assert again["rows"] == cache + pre
    assert again["meta"]["date"] == "2026-03-03 (cache rows 2026-02-02)"
    full = merge_results(old, meta, cache, pre, None)
    assert full["rows"] == cache + pre and full["meta"]["date"] == "2026-02-02"
