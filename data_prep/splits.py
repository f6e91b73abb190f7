"""The synthetic train / val split that ``python train.py`` (``data=synthetic``) creates on first use.

The library never builds caches itself (data flows one way: data_prep -> cache -> unitraj_awta); the entry
point hands `synthetic_split_maker(cfg.data)` to the datamodule as its ``prepare`` hook, which Lightning
runs once per node before the loaders are built.
"""

from __future__ import annotations

import fcntl
import json
import logging
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Any

from data_prep.pipeline import run_pipeline
from data_prep.synthetic import SyntheticSource
from unitraj_awta.data.samples import SampleConfig

log = logging.getLogger(__name__)

# validation scenes are drawn with another seed so that no scene is shared with training
VAL_SEED_OFFSET = 1_000_003


@contextmanager
def creation_lock(cache_dir: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``<cache_dir>.lock`` (flock): processes that would create the same split
    at once (the local rank 0 of every node on a shared file system, two study runs) take turns, and the
    later ones find the finished split."""
    cache_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(cache_dir.with_name(cache_dir.name + ".lock"), "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def ensure_synthetic_split(cache_dir: str | Path, num_scenes: int, seed: int, cfg: SampleConfig,
                           workers: int = 1) -> None:
    """Create (or finish) a synthetic cache at `cache_dir` unless a complete one is there; refuse a folder
    that holds another split. Safe to call from several processes at once (`creation_lock`)."""
    with creation_lock(Path(cache_dir)):
        _ensure_split(Path(cache_dir), num_scenes, seed, cfg, workers)


def _ensure_split(cache_dir: Path, num_scenes: int, seed: int, cfg: SampleConfig, workers: int) -> None:
    manifest = cache_dir / "manifest.json"
    if manifest.is_file():
        found = json.loads(manifest.read_text())
        args = found.get("source_args", {})
        if (found.get("source") != "synthetic" or args.get("num_scenes") != num_scenes
                or args.get("seed") != seed):
            raise ValueError(f"{cache_dir} holds another split ({found.get('source')}, "
                             f"num_scenes={args.get('num_scenes')}, seed={args.get('seed')}); asked for "
                             f"num_scenes={num_scenes}, seed={seed}: use another data dir or delete it")
        if found.get("complete"):
            return
    log.info("creating synthetic split %s (%d scenes, seed %d)", cache_dir, num_scenes, seed)
    run_pipeline(SyntheticSource(num_scenes, seed=seed), cache_dir, cfg, workers=workers, progress=False,
                 source_args={"num_scenes": num_scenes, "seed": seed})


def ensure_synthetic_splits(data_cfg: Mapping[str, Any]) -> None:
    """Both splits of a data config with a ``synthetic: {train_scenes, val_scenes, seed}`` block."""
    synthetic = data_cfg.get("synthetic")
    if not synthetic:
        return
    sample = SampleConfig.from_dict(dict(data_cfg["sample"]))
    seed = int(synthetic.get("seed", 0))
    ensure_synthetic_split(data_cfg["train_dir"], int(synthetic["train_scenes"]), seed, sample)
    ensure_synthetic_split(data_cfg["val_dir"], int(synthetic["val_scenes"]), seed + VAL_SEED_OFFSET, sample)


def synthetic_split_maker(data_cfg: Mapping[str, Any]) -> Callable[[], None] | None:
    """The datamodule's ``prepare`` hook for `data_cfg`: creates its synthetic splits, or None when the
    config names existing caches (no ``synthetic`` block)."""
    if not data_cfg.get("synthetic"):
        return None
    frozen = {k: data_cfg[k] for k in ("synthetic", "sample", "train_dir", "val_dir")}
    # a partial of a module-level function, not a closure: ddp_spawn pickles the datamodule
    return partial(ensure_synthetic_splits, frozen)
