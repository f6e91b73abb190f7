"""Synthetic scenes written in the raw formats (AV2 parquet + JSON, one WOMD TFRecord), for the benchmarks
that read raw files: `bench_readers` and `bench_cache` measure the readers and the cache on the same exports."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from data_prep.synthetic import generate_scene
from data_prep.writers import write_av2_scenario, write_womd_tfrecord
from unitraj_awta.scene import Scene


def write_synthetic_exports(tmp: Path, num_scenes: int, seed: int = 7) -> list[Scene]:
    """Write `num_scenes` dense synthetic scenes to `tmp/av2_raw/` and `tmp/womd_raw/synthetic.tfrecord`."""
    scenes = [generate_scene(np.random.default_rng([seed, i]), i, dense=True, seed=seed) for i in range(num_scenes)]
    for scene in scenes:
        write_av2_scenario(scene, tmp / "av2_raw")
    (tmp / "womd_raw").mkdir()
    write_womd_tfrecord(tmp / "womd_raw" / "synthetic.tfrecord", scenes)
    return scenes
