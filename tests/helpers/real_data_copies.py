"""Copies and edits of the real sample data, CLI runs, fault injection and tiny training runs: the
setup of the tests/test_reliability_*.py files (issue 14's fault cases)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[2]
DATA = Path("/work/shared/data")
WOMD = DATA / "womd" / "motion_data_one_scenario.tfrecord"
AV2_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
AV2_DIR = DATA / "av2" / AV2_ID
SN_MINI = DATA / "scenarionet" / "nuscenes_mini"


def cli(*args: str, env: dict | None = None, timeout: int = 600) -> subprocess.CompletedProcess:
    """`python -m data_prep ARGS` from the repository root; returns the finished process."""
    full_env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run([sys.executable, "-m", "data_prep", *args, "--no-progress"], cwd=REPO, env=full_env,
                          capture_output=True, text=True, timeout=timeout)


def copy_tree(src: Path, dst: Path) -> Path:
    """A writable copy of read-only sample data."""
    shutil.copytree(src, dst)
    for root, dirs, files in os.walk(dst):
        for name in dirs + files:
            os.chmod(os.path.join(root, name), 0o755 if name in dirs else 0o644)
    os.chmod(dst, 0o755)
    return dst


def av2_copy(tmp: Path) -> Path:
    """A writable AV2 split folder holding the real sample scenario; returns the split folder."""
    split = tmp / "av2"
    split.mkdir()
    copy_tree(AV2_DIR, split / AV2_ID)
    return split


def av2_parquet(split: Path) -> Path:
    return split / AV2_ID / f"scenario_{AV2_ID}.parquet"


def edit_av2_table(split: Path, edit) -> None:
    """Rewrite the sample scenario's parquet with `edit(dict of numpy columns) -> dict`."""
    path = av2_parquet(split)
    table = pq.read_table(path)
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    cols = edit(cols)
    new = pa.table({name: pa.array(values, type=table.schema.field(name).type) for name, values in cols.items()},
                   schema=table.schema)
    pq.write_table(new, path)


def manifest(out: Path) -> dict:
    return json.loads((Path(out) / "manifest.json").read_text())


def digest(folder: Path) -> dict[str, bytes]:
    """Every file of a folder (relative path -> bytes)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def np_save_failing_after(n_ok: int):
    """A stand-in for np.save that writes `n_ok` files, then fails as a full disk does."""
    import errno

    calls = {"n": 0}
    real = np.save

    def save(path, arr, **kw):
        calls["n"] += 1
        if calls["n"] > n_ok:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, arr, **kw)

    return save


