"""`unitraj_awta.atomic_io`: what every result file is written with (no half file, no temporary left)."""

import errno
import json
import os

import numpy as np
import pytest

from unitraj_awta import atomic_io
from unitraj_awta.atomic_io import replacing, write_json_atomic, write_npz_atomic, write_text_atomic
from unitraj_awta.data import cache


def _disk_full(*_args):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_npz_lands_at_exactly_the_name_and_loads_without_pickle(tmp_path):
    a = {"x": np.arange(1000, dtype=np.float32).reshape(10, 100), "name": np.array("run")}
    write_npz_atomic(tmp_path / "eval", **a)  # np.savez alone would write "eval.npz"
    write_npz_atomic(tmp_path / "eval.z.npz", compressed=True, **{k: np.zeros(100_000) for k in "ab"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval", "eval.z.npz"]
    with np.load(tmp_path / "eval", allow_pickle=False) as got:
        np.testing.assert_array_equal(got["x"], a["x"])
        assert str(got["name"]) == "run"
    # compressed really deflates: 2 x 800 kB of zeros
    assert (tmp_path / "eval.z.npz").stat().st_size < 20_000


def test_json_keeps_order_unless_sorted_and_ends_with_a_newline(tmp_path):
    write_json_atomic(tmp_path / "a.json", {"oracle": 1, "cv": 2})
    write_json_atomic(tmp_path / "b.json", {"oracle": 1, "cv": 2}, sort_keys=True, indent=1)
    assert list(json.loads((tmp_path / "a.json").read_text())) == ["oracle", "cv"]
    assert (tmp_path / "b.json").read_text() == '{\n "cv": 2,\n "oracle": 1\n}\n'


@pytest.mark.parametrize("write", [
    lambda p: write_text_atomic(p, "new"),
    lambda p: write_json_atomic(p, {"new": 1}),
    lambda p: write_npz_atomic(p, x=np.ones(3)),
])
def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch, write):
    path = tmp_path / "metrics.json"
    path.write_text("old")
    monkeypatch.setattr(atomic_io.os, "fsync", _disk_full)  # the disk fills while flushing
    with pytest.raises(OSError, match="No space left"):
        write(path)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def test_an_error_inside_the_block_renames_nothing(tmp_path):
    path = tmp_path / "plot.png"
    with pytest.raises(RuntimeError), replacing(path) as f:
        f.write(b"half a png")
        raise RuntimeError("savefig failed")
    assert not list(tmp_path.iterdir())
    with replacing(path) as f:
        f.write(b"png")
    assert path.read_bytes() == b"png" and [p.name for p in tmp_path.iterdir()] == ["plot.png"]


def test_the_cache_manifest_write_names_the_file_in_a_cache_error(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic_io.os, "fsync", _disk_full)
    with pytest.raises(cache.CacheError, match=r"manifest\.json: cannot write: No space left on device"):
        cache.write_json_atomic(tmp_path / "manifest.json", {"complete": True})
    assert not list(tmp_path.iterdir())


def test_the_temporary_name_says_which_machine_and_process_wrote_it(monkeypatch):
    monkeypatch.setattr(atomic_io.socket, "gethostname", lambda: "node-07.cluster.example")
    assert atomic_io.tmp_suffix() == f".tmp-node-07-{os.getpid()}"
