"""history.csv through `HistoryLogger` (Lightning's CSV experiment writer): one row per epoch, columns in the
order they appear, widened in place, continued (not deleted) by a resumed run, replayed epochs replaced; the
per-step stream of self.log values is not part of it; a run without any user logger still writes it."""

import csv
import json
import math
from pathlib import Path

import pytest

from tests.helpers.train_runs import train_tiny
from unitraj_awta.history import HistoryLogger, read_history


def rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open() as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def test_rows_columns_in_order_and_widened(tmp_path):
    log = HistoryLogger(tmp_path)
    log.log_epoch({"minFDE6": 3.0, "epoch": 0, "global_step": 4, "lr": 1e-3})
    log.log_metrics({"train/loss_step": 9.0, "epoch": 0}, step=3)  # Lightning's stream: ignored
    log.log_epoch({"minFDE6": 2.0, "epoch": 1, "global_step": 8, "lr": 5e-4, "top_n": 3})  # a new column
    log.finalize("success")
    header, body = rows(tmp_path / "history.csv")
    assert header == ["minFDE6", "epoch", "global_step", "lr", "top_n"]  # no "step", not sorted
    assert [r["epoch"] for r in body] == ["0", "1"] and body[0]["top_n"] == "" and body[1]["top_n"] == "3"
    got = read_history(tmp_path / "history.csv")
    assert math.isnan(got[0]["top_n"]) and got[1]["minFDE6"] == 2.0


def test_resume_continues_the_file_and_replaces_replayed_epochs(tmp_path):
    (tmp_path / "metrics.json").write_text("{}")  # the run folder holds other files: all kept
    first = HistoryLogger(tmp_path)
    for epoch in range(3):
        first.log_epoch({"epoch": epoch, "minFDE6": 10.0 - epoch, "temperature": 5.0})
    # a new process resumed from the checkpoint of epoch 0: it trains epochs 1 and 2 again
    resumed = HistoryLogger(tmp_path)
    resumed.log_epoch({"epoch": 1, "minFDE6": 8.5, "temperature": 4.0, "eps": 0.1})
    header, body = rows(tmp_path / "history.csv")
    assert header == ["epoch", "minFDE6", "temperature", "eps"]
    assert [(r["epoch"], r["minFDE6"], r["eps"]) for r in body] == [("0", "10.0", ""), ("1", "8.5", "0.1")]
    resumed.log_epoch({"epoch": 2, "minFDE6": 7.5, "temperature": 3.0, "eps": 0.05})
    assert [r["epoch"] for r in rows(tmp_path / "history.csv")[1]] == ["0", "1", "2"]
    assert (tmp_path / "metrics.json").is_file()


def test_a_run_without_a_user_logger_writes_its_history(tmp_path):
    run = train_tiny(tmp_path, "logger=none", "trainer.max_epochs=2")
    header, body = rows(run / "history.csv")
    assert header[:4] == ["minADE6", "minFDE6", "miss_rate", "brier_minFDE6"]
    for key in ("epoch", "global_step", "train_loss", "lr", "train_epoch_s", "temperature", "eff_hyp"):
        assert key in header, key
    assert all(1.0 <= float(r["eff_hyp"]) <= 6.0 for r in body)  # exp(entropy) of 6 modes' win shares
    assert [int(r["epoch"]) for r in body] == [0, 1] and [int(r["global_step"]) for r in body] == [1, 2]
    assert float(body[1]["minFDE6"]) == pytest.approx(json.loads((run / "metrics.json").read_text())["minFDE6"])
    assert sorted(p.name for p in run.iterdir() if p.suffix == ".csv") == ["history.csv"]  # nothing else of it
