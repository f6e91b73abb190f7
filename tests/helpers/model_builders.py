"""Helpers for the model tests (no tests here): compose a model config the way train.py does."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

from unitraj_awta.models.intention_points import compute_intention_points, save_intention_points
from unitraj_awta.optim import OPTIM_KEYS

CONF = Path(__file__).resolve().parents[2] / "conf"
DATA = {"agent_feat_dim": 39, "map_feat_dim": 29, "future_len": 60, "past_len": 21}
TINY = ("wayformer_tiny", "wayformer_polyline_tiny", "mtr_tiny")


@functools.cache
def _network(name: str) -> dict:
    """The network part of conf/model/<name>.yaml composed as train.py composes it, interpolations kept."""
    with initialize_config_dir(str(CONF), version_base="1.3"):
        model = compose("train", [f"model={name}", "run_dir=/tmp/unused", "run_name=x"]).model
    return {k: v for k, v in OmegaConf.to_container(model, resolve=False).items() if k not in OPTIM_KEYS}


def model_config(name: str, data: dict | None = None, **overrides):
    """The `model` node of conf/model/<name>.yaml (its network part) with the data keys interpolated."""
    cfg = OmegaConf.merge({"data": data or DATA}, {"model": _network(name)}, {"model": overrides})
    return cfg.model


def build(name: str, seed: int = 0, data: dict | None = None, **overrides) -> torch.nn.Module:
    """Instantiate a model config under a seed."""
    torch.manual_seed(seed)
    return instantiate(model_config(name, data, **overrides))


def intention_file(path: Path, k: int = 64, seed: int = 0) -> Path:
    """An npz of k intention points per type, from k-means on random endpoints."""
    rng = np.random.default_rng(seed)
    ends = rng.normal(size=(600, 2)) * [40.0, 10.0] + [30.0, 0.0]
    types = rng.integers(1, 4, size=600)
    save_intention_points(path, compute_intention_points(ends, types, k, seed=seed, n_init=1))
    return path
