"""`HistoryLogger`: a run's ``history.csv``, one row per validated epoch, written through Lightning's logger API.

The entry point (train.py) attaches it beside the user's logger (wandb / TensorBoard / CSV / none). The
`ForecastModule` hands it one row per epoch at the end of each fitting validation (`log_epoch`): the val
metrics (``minADE6``, ``minFDE6``, ...), ``epoch``, ``global_step``, ``train_loss``, ``lr``,
``train_epoch_s`` and whatever the loss method reports (``temperature``, ``T0``, ``rho``, ``top_n``,
``depth``...). The per-step stream of ``self.log`` values goes to the user's logger, not here.

Writing is Lightning's CSV experiment writer (`_ExperimentWriter`: buffered rows, the header widened when a
new column appears), with three differences for a history that outlives a process: columns keep the order
they first appeared in (not sorted), no extra ``step`` column (``global_step`` is in the row), and an
existing file is continued, not deleted: a resumed run appends, and replaces the rows of the epochs it trains
again (those after its checkpoint). Like every Lightning logger it writes on global rank zero only.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lightning.fabric.loggers.csv_logs import _ExperimentWriter
from lightning.pytorch.loggers import Logger
from lightning.pytorch.utilities import rank_zero_only

HISTORY_FILE = "history.csv"


class HistoryWriter(_ExperimentWriter):
    """Lightning's CSV writer for ``<log_dir>/history.csv`` that continues an existing file (see module)."""

    NAME_METRICS_FILE = HISTORY_FILE

    def __init__(self, log_dir: str) -> None:
        self._replayed_checked = False
        super().__init__(log_dir)
        if self._fs.isfile(self.metrics_file_path):  # a resumed run: continue its columns
            with self._fs.open(self.metrics_file_path, "r", newline="") as f:
                self.metrics_keys = next(csv.reader(f), [])

    def _check_log_dir_exists(self) -> None:
        """The run folder holds other files (and, on resume, this one): keep them all."""

    def log_metrics(self, metrics_dict: dict[str, float], step: int | None = None) -> None:
        """Buffer one row (tensors -> Python numbers), without Lightning's ``step`` column."""
        self.metrics.append({k: v.item() if hasattr(v, "item") else v for k, v in metrics_dict.items()})

    def _record_new_keys(self) -> set[str]:
        """New columns go last, in the order they first appear."""
        new = [k for row in self.metrics for k in row if k not in self.metrics_keys]
        new = list(dict.fromkeys(new))
        self.metrics_keys.extend(new)
        return set(new)

    def save(self) -> None:
        if self.metrics and not self._replayed_checked:
            self._drop_replayed_epochs()
        super().save()

    def _drop_replayed_epochs(self) -> None:
        """Once, before the first rows of this process: drop the file's rows of epochs at or after the first
        one logged now (a run resumed from a checkpoint older than its last row trains them again)."""
        self._replayed_checked = True
        first = self.metrics[0].get("epoch")
        if first is None or not self._fs.isfile(self.metrics_file_path):
            return
        with self._fs.open(self.metrics_file_path, "r", newline="") as f:
            rows = list(csv.DictReader(f))
        kept = [r for r in rows if r.get("epoch") in ("", None) or float(r["epoch"]) < float(first)]
        if len(kept) < len(rows):
            with self._fs.open(self.metrics_file_path, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=self.metrics_keys)
                writer.writeheader()
                writer.writerows(kept)


class HistoryLogger(Logger):
    """``<save_dir>/history.csv``: one row per validated epoch (`log_epoch`), written on rank zero.

    Lightning's per-step stream (`log_metrics`, the ``self.log`` values) is not part of the history: the
    user's logger records it.
    """

    def __init__(self, save_dir: str | Path) -> None:
        super().__init__()
        self._save_dir = str(save_dir)
        self._experiment: HistoryWriter | None = None

    @property
    def name(self) -> str:
        return "history"

    @property
    def version(self) -> str:
        return ""

    @property
    def save_dir(self) -> str:
        return self._save_dir

    @property
    def log_dir(self) -> str:
        return self._save_dir

    @property
    def path(self) -> Path:
        return Path(self._save_dir) / HISTORY_FILE

    @property
    def experiment(self) -> HistoryWriter:
        if self._experiment is None:
            self._experiment = HistoryWriter(self._save_dir)
        return self._experiment

    @rank_zero_only
    def log_hyperparams(self, params: Any, *args: Any, **kwargs: Any) -> None:
        """Nothing: the run's configuration is ``resolved_config.yaml``."""

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        """Lightning's per-step stream: not part of the history (see the class)."""

    @rank_zero_only
    def log_epoch(self, row: Mapping[str, Any]) -> None:
        """Append `row` (one epoch: column -> number) and write it to disk at once."""
        self.experiment.log_metrics(dict(row))
        self.experiment.save()

    @rank_zero_only
    def save(self) -> None:
        super().save()
        if self._experiment is not None:
            self._experiment.save()

    @rank_zero_only
    def finalize(self, status: str) -> None:
        if self._experiment is not None:
            self.save()


def read_history(path: str | Path) -> list[dict[str, float]]:
    """Rows of a ``history.csv`` as floats (empty cells -> NaN)."""
    with Path(path).open() as f:
        return [{k: float(v) if v not in ("", None) else math.nan for k, v in r.items()} for r in csv.DictReader(f)]
