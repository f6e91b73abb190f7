"""Resume is exact: 2 epochs straight == 1 epoch + resume from last.ckpt for the second (weights and
temperature); and everything the module logs reaches the logger."""

import csv
import json
from pathlib import Path

import pytest
import torch

from tests.helpers.train_runs import fit


def history(run: Path) -> list[dict]:
    with (run / "history.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.mark.slow  # among the longest of the suite (--durations); CI runs it
def test_resume_matches_uninterrupted_run(tmp_path):
    loss = "awta"
    straight = fit(tmp_path, "straight", f"loss={loss}")
    # the same run stopped after its first epoch (4 batches of 16), as if killed, then resumed
    first = fit(tmp_path, "first", f"loss={loss}", "trainer.max_steps=4")
    assert [r["epoch"] for r in history(first)] == ["0"]
    # resumed in its own folder: its history.csv continues (HistoryLogger), one row per epoch
    resumed = fit(tmp_path, "first", f"loss={loss}", f"ckpt_path={first / 'checkpoints' / 'last.ckpt'}")
    assert resumed == first and [r["epoch"] for r in history(resumed)] == ["0", "1"]
    launches = json.loads((resumed / "machine.json").read_text())  # one entry per launch
    assert [e["resumed"] for e in launches] == [False, True]
    assert history(resumed)[0] == history(straight)[0] | {"train_epoch_s": history(resumed)[0]["train_epoch_s"]}

    a = torch.load(straight / "checkpoints" / "last.ckpt", weights_only=True)
    b = torch.load(resumed / "checkpoints" / "last.ckpt", weights_only=True)
    assert a["epoch"] == b["epoch"] == 1 and a["global_step"] == b["global_step"] == 8
    for key, value in a["state_dict"].items():
        torch.testing.assert_close(b["state_dict"][key], value, rtol=1e-6, atol=1e-7, msg=key)
    ha, hb = history(straight)[-1], history(resumed)[-1]
    assert float(hb["temperature"]) == float(ha["temperature"]) == pytest.approx(10.0 * 0.834)
    assert float(hb["lr"]) == pytest.approx(float(ha["lr"]), rel=1e-9)
    assert float(hb["minFDE6"]) == pytest.approx(float(ha["minFDE6"]), rel=1e-6)

    # what the module logs (conf/logger/csv.yaml -> <run>/csv/metrics.csv)
    with (straight / "csv" / "metrics.csv").open() as f:
        columns = next(csv.reader(f))
    for key in ("train/loss_step", "train/loss_epoch", "train/reg_epoch", "train/cls_epoch", "train/temperature",
                "train/lr", "train/effective_hypotheses", "train/effective_hypotheses_epoch",
                "train/winner_share/00", "train/winner_share/05", "val/minADE6", "val/minFDE6", "val/miss_rate",
                "val/brier_minFDE6", "val/loss"):
        assert key in columns, key
