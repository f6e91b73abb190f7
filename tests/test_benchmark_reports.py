"""The report builders of benchmarks/: the performance table reads what the benchmarks wrote and judges it
against the goals; the study's grid launches one tagged run per schedule and keeps the table's own run."""

import json

from benchmarks import performance_report


def _write(results, name, rows, date="2026-12-14"):
    (results / f"{name}.json").write_text(json.dumps({"meta": {"machine": "cpu-x", "date": date}, "rows": rows}))


def test_performance_report_judges_each_number_against_its_goal(tmp_path):
    _write(tmp_path, "data", [{"preset": "wayformer", "vs_unitraj": 0.1, "samples_per_s_per_core": 500.0,
                               "read_samples_per_s_0w": 400.0},
                              {"preset": "mtr", "vs_unitraj": 0.35}])
    text = performance_report.build(tmp_path)
    lines = {ln.split(" | ")[1]: ln for ln in text.splitlines() if ln.startswith("| cache") or ln.startswith("| loss")}
    assert "0.1 x UniTraj" in lines["bytes / sample, Wayformer sizes"] and "**yes**" in lines[
        "bytes / sample, Wayformer sizes"]
    assert "**no**" in lines["bytes / sample, MTR sizes"]  # 0.35 > 0.2
    assert "cpu-x, 2026-12-14" in lines["bytes / sample, MTR sizes"]
    # a benchmark that has not run is reported as such, with the command that measures it
    k6 = lines["aWTA objective fwd+bwd, wayformer shapes, K = 6, 1 thread: ours / official WTA path"]
    assert "not measured" in k6 and "`python -m benchmarks.bench_losses`" in k6
    gpu = next(ln for ln in text.splitlines() if "MTR paper size, bf16 training step, samples/s/GPU" in ln)
    assert "not measured: no GPU lent" in gpu and "`python -m benchmarks.gpu_step`" in gpu


def test_performance_report_loss_rows_judge_the_official_wta_path(tmp_path):
    _write(tmp_path, "losses", [{"case": "wayformer", "K": 64, "threads": 2, "ours_over_official_wta": 1.3,
                                 "speedup_vs_official_awta": 25.0, "ours_fraction_of_bandwidth": 0.4},
                                {"case": "mtr", "K": 6, "threads": 1, "ours_over_official_wta": 0.5,
                                 "speedup_vs_official_awta": 4.0}])
    lines = {ln.split(" | ")[1]: ln for ln in performance_report.build(tmp_path).splitlines() if ln.startswith("| loss")}
    assert "**no**" in lines["aWTA objective fwd+bwd, wayformer shapes, K = 64, 2 threads: ours / official WTA path"]
    assert "**yes**" in lines["aWTA objective fwd+bwd, wayformer shapes, K = 64, 2 threads: speed-up"]
    assert "**no**" in lines["aWTA objective fwd+bwd, mtr shapes, K = 6, 1 thread: speed-up"]  # 4x < 5x
    assert "40 %" in lines["aWTA objective, wayformer shapes, K = 64, 2 threads: fraction of the copy bandwidth"]


def test_performance_report_marks_a_missing_row(tmp_path):
    _write(tmp_path, "models", [{"config": "wayformer", "bf16_autocast": False, "step_s": 7.5,
                                 "peak_rss_bytes": 2.0e9}])
    text = performance_report.build(tmp_path)
    step = next(ln for ln in text.splitlines() if "Wayformer paper size, batch 32, fp32 |" in ln)
    rss = next(ln for ln in text.splitlines() if "fp32, peak RSS" in ln)
    mtr = next(ln for ln in text.splitlines() if "MTR paper size (6 queries), batch 32, fp32" in ln)
    assert "7.5 s" in step and "**no**" in step  # goal <= 6 s
    assert "2 GB" in rss and "**yes**" in rss
    assert "no row" in mtr
