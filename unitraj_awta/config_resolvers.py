"""The OmegaConf resolvers that conf/ uses, registered by every entry point before it composes conf/.

Sizes that follow from other settings are derived here rather than written by hand in the configs:

    agent_feat_dim: ${agent_feat_dim:${data.sample.past_len}}   # 18 + past_len (features.agent_feat_dim)
    map_feat_dim: ${map_feat_dim:}                                # features.MAP_FEAT_DIM (29)
    run_name: ${run_name_of:${hydra:job.override_dirname},${hydra:job.name}}

train.py, evaluate.py, `python -m data_prep`, the studies and tests/conftest.py call `register_resolvers()`;
code that composes conf/ itself must call it too (a config that uses a resolver nobody registered fails to
resolve with "Unsupported interpolation type").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from omegaconf import OmegaConf

from unitraj_awta.data.features import MAP_FEAT_DIM, agent_feat_dim


def run_name_of(overrides: str, name: str) -> str:
    """The logger's run name: the job's overrides (``loss.T0=5,loss=awta``), else the job's name."""
    return overrides or name


def map_feat_dim() -> int:
    """Per-point map feature width: 9 + the polyline types (`features.MAP_FEAT_DIM`)."""
    return MAP_FEAT_DIM


RESOLVERS: dict[str, Callable[..., Any]] = {"agent_feat_dim": agent_feat_dim, "map_feat_dim": map_feat_dim, "run_name_of": run_name_of}


def register_resolvers() -> None:
    """Register `RESOLVERS` with OmegaConf (again: a second call replaces them by the same functions)."""
    for name, fn in RESOLVERS.items():
        OmegaConf.register_new_resolver(name, fn, replace=True)
