"""`model=mtr_nms` out of the box: train.py computes the 64 k-means intention points of the training cache
once, stores them beside it, reuses them, and an explicit file still wins."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

import unitraj_awta.models.intention_points as ip
from data_prep.intention_points import endpoints_from_cache, ensure_intention_points, stored_path
from tests.helpers.model_builders import intention_file
from tests.helpers.train_runs import REPO, TINY, run_script


def synthetic_cache(path: Path, scenes: int) -> Path:
    from data_prep.__main__ import main as prep

    assert prep(["synthetic", "--output", str(path), "--num-scenes", str(scenes), "--no-progress"]) in (0, None)
    return path


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    """A synthetic training cache with more than 64 VEHICLE samples (~3.5 per scene)."""
    return synthetic_cache(tmp_path_factory.mktemp("ip") / "train", 30)


def no_kmeans(*_, **__):
    raise AssertionError("k-means ran although stored points should have been reused")


def test_computed_once_stored_beside_the_cache_then_reused(cache, monkeypatch, caplog):
    path = stored_path(cache, 64)
    path.unlink(missing_ok=True)
    with caplog.at_level(logging.INFO, logger="data_prep.intention_points"):
        got_path, points = ensure_intention_points(cache, 64)
    assert got_path == path == cache.parent / "train.intention_points_k64_seed0.npz" and path.is_file()
    assert str(path) in caplog.text  # says where
    assert list(points) == ["VEHICLE"] and points["VEHICLE"].shape == (64, 2)
    # exactly k-means (k=64, seed 0) of the predicted agents' endpoints in their own frame
    ends, types = endpoints_from_cache(cache)
    np.testing.assert_array_equal(points["VEHICLE"], ip.compute_intention_points(ends, types, 64, seed=0)["VEHICLE"])
    assert ip.load_intention_meta(path)["k"] == 64
    assert not list(cache.parent.glob("*.tmp-*"))  # no temporary file left behind

    caplog.clear()
    monkeypatch.setattr(ip, "compute_intention_points", no_kmeans)
    with caplog.at_level(logging.INFO, logger="data_prep.intention_points"):
        _, again = ensure_intention_points(cache, 64)
    assert "reusing" in caplog.text
    np.testing.assert_array_equal(again["VEHICLE"], points["VEHICLE"])


def test_a_rebuilt_cache_gets_new_points(tmp_path, monkeypatch):
    cache = synthetic_cache(tmp_path / "train", 30)
    ensure_intention_points(cache, 64)
    manifest = cache / "manifest.json"
    found = json.loads(manifest.read_text())
    found["rebuilt"] = True  # any change of the manifest: another cache
    manifest.write_text(json.dumps(found))
    calls = []
    real = ip.compute_intention_points
    monkeypatch.setattr(ip, "compute_intention_points", lambda *a, **k: calls.append(1) or real(*a, **k))
    ensure_intention_points(cache, 64)
    assert calls == [1]


def test_too_few_samples_for_64_clusters_is_a_clear_error(tmp_path):
    small = synthetic_cache(tmp_path / "train", 6)
    with pytest.raises(ValueError, match=r"train'.* samples .*VEHICLE \d+.*at least 64 VEHICLE samples"):
        ensure_intention_points(small, 64)
    assert not stored_path(small, 64).exists()


def test_waiting_rank_reads_what_rank_zero_stored(cache, monkeypatch):
    ensure_intention_points(cache, 64)
    monkeypatch.setattr(ip, "compute_intention_points", no_kmeans)
    _, points = ensure_intention_points(cache, 64, wait_s=5)
    assert points["VEHICLE"].shape == (64, 2)
    with pytest.raises(TimeoutError, match="k32"):
        ensure_intention_points(cache, 32, wait_s=0.1)


class _DataModule:
    def __init__(self):
        self.prepared = 0

    def prepare_data(self):
        self.prepared += 1


def test_train_fills_null_points_inline_and_an_explicit_file_wins(cache, tmp_path, monkeypatch):
    import train

    monkeypatch.delenv("LOCAL_RANK", raising=False)
    cfg = OmegaConf.create({"data": {"train_dir": str(cache)},
                            "model": {"intention_points": None, "num_queries": 64}})
    dm = _DataModule()
    train.fill_intention_points(cfg, dm)
    assert dm.prepared == 1
    inline = cfg.model.intention_points
    stored = ip.load_intention_points(stored_path(cache, 64))["VEHICLE"]
    np.testing.assert_array_equal(np.asarray(inline["VEHICLE"], np.float32), stored)
    table = ip.resolve_intention_points(OmegaConf.to_container(inline), 64)
    np.testing.assert_array_equal(table["VEHICLE"], stored)

    explicit = str(intention_file(tmp_path / "mine.npz"))
    cfg = OmegaConf.create({"data": {"train_dir": str(cache)},
                            "model": {"intention_points": explicit, "num_queries": 64}})
    monkeypatch.setattr(ip, "compute_intention_points", no_kmeans)
    train.fill_intention_points(cfg, dm)
    assert cfg.model.intention_points == explicit and dm.prepared == 1
    wayformer = OmegaConf.create({"data": {"train_dir": str(cache)}, "model": {"num_queries": 64}})
    train.fill_intention_points(wayformer, dm)
    assert "intention_points" not in wayformer.model


@pytest.mark.slow  # among the longest of the suite (--durations); CI runs it
def test_train_py_mtr_nms_runs_with_no_extra_step(tmp_path):
    """`python train.py model=mtr_tiny_nms loss=wta` on a fresh synthetic split: the split is created,
    its points computed and stored beside it, and the run carries them in its config."""
    run_script(["train.py", "model=mtr_tiny_nms", "loss=wta", f"paths.data_dir={tmp_path / 'data'}",
                f"paths.output_dir={tmp_path / 'out'}", "logger=none", "trainer.max_epochs=1",
                "trainer.limit_train_batches=1", "trainer.limit_val_batches=1", *TINY,
                "data.synthetic.train_scenes=30"])
    train_dir = next((tmp_path / "data").glob("synthetic_*")) / "train"
    stored = ip.load_intention_points(stored_path(train_dir, 64))["VEHICLE"]
    run = next((tmp_path / "out" / "runs").iterdir())
    resolved = OmegaConf.load(run / "resolved_config.yaml")
    np.testing.assert_array_equal(np.asarray(resolved.model.intention_points.VEHICLE, np.float32), stored)
    assert (run / "metrics.json").is_file()
    assert REPO.is_dir()
