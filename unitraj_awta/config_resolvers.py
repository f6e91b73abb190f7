"""The OmegaConf resolvers that conf/ uses, registered by every entry point before it composes conf/.

Sizes that follow from other settings are derived here rather than written by hand in the configs:

    agent_feat_dim: ${agent_feat_dim:${data.sample.past_len}}   # 18 + past_len (features.agent_feat_dim)
    map_feat_dim: ${map_feat_dim:}                                # features.MAP_FEAT_DIM (29)
    run_name: ${run_name_of:${hydra:job.override_dirname},${hydra:job.name}}
    milestones: ${epochs_at:${trainer.max_epochs},[0.4,0.6,0.8,0.9]}  # [6, 9, 12, 14] for 15 epochs

train.py, evaluate.py, `python -m data_prep`, the studies and tests/conftest.py call `register_resolvers()`;
code that composes conf/ itself must call it too (a config that uses a resolver nobody registered fails to
resolve with "Unsupported interpolation type").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from omegaconf import ListConfig, OmegaConf

from unitraj_awta.data.features import MAP_FEAT_DIM, agent_feat_dim


def run_name_of(overrides: str, name: str) -> str:
    """The logger's run name: the job's overrides (``loss.T0=5,loss=awta``), else the job's name."""
    return overrides or name


def map_feat_dim() -> int:
    """Per-point map feature width: 9 + the polyline types (`features.MAP_FEAT_DIM`)."""
    return MAP_FEAT_DIM


def epochs_at(max_epochs: int, fractions: Sequence[float]) -> ListConfig:
    """Epoch numbers at the given fractions of a run of `max_epochs` (rounded), e.g. LR milestones that
    follow the run's length: (10, [0.4, 0.9]) -> [4, 9]; (30, [0.4, 0.9]) -> [12, 27]."""
    max_epochs = int(max_epochs)
    if max_epochs < 1:
        raise ValueError(f"epochs_at: max_epochs must be >= 1, got {max_epochs}")
    bad = [f for f in fractions if not 0.0 <= float(f) <= 1.0]
    if bad:
        raise ValueError(f"epochs_at: fractions must lie in [0, 1], got {bad}")
    # a ListConfig, not a list: OmegaConf.resolve (`--cfg job --resolve`) cannot store a plain list in place
    return OmegaConf.create([int(round(float(f) * max_epochs)) for f in fractions])


RESOLVERS: dict[str, Callable[..., Any]] = {"agent_feat_dim": agent_feat_dim, "map_feat_dim": map_feat_dim,
                                            "run_name_of": run_name_of, "epochs_at": epochs_at}


def register_resolvers() -> None:
    """Register `RESOLVERS` with OmegaConf (again: a second call replaces them by the same functions)."""
    for name, fn in RESOLVERS.items():
        OmegaConf.register_new_resolver(name, fn, replace=True)
