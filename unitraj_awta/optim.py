"""The optimisation part of a model config, and learning-rate schedules that torch does not ship.

A model config (conf/model/*.yaml) holds the network's arguments and, nested beside them from
conf/model/optim/, how it trains: ``optimizer`` and ``scheduler`` (``_target_`` with ``_partial_: true``,
as lightning-hydra-template), ``scheduler_interval`` and ``gradient_clip_val``. `split_model_config`
separates the two; `configure_optimization` builds what ``LightningModule.configure_optimizers`` returns.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch.optim.lr_scheduler import LambdaLR

#: the keys of a model config that say how it trains (conf/model/optim/), not what the network is
OPTIM_KEYS = ("optimizer", "scheduler", "scheduler_interval", "gradient_clip_val")


def split_model_config(model: Mapping) -> tuple[dict[str, Any], dict[str, Any]]:
    """(network arguments, optimisation settings) of a model config, as plain resolved dicts.

    The network part is what ``instantiate`` builds the model from (``_target_`` and its arguments); the
    optimisation part holds the `OPTIM_KEYS` present (none for a bare network config).
    """
    items = OmegaConf.to_container(model, resolve=True) if isinstance(model, DictConfig) else model
    assert isinstance(items, Mapping), f"a model config is a mapping, got {type(items).__name__}"
    plain = {str(k): v for k, v in items.items()}
    network = {k: v for k, v in plain.items() if k not in OPTIM_KEYS}
    optim = {k: v for k, v in plain.items() if k in OPTIM_KEYS}
    return network, optim


def network_config(model: Mapping) -> dict[str, Any]:
    """The network part of a model config: ``instantiate(network_config(cfg.model))`` builds the model."""
    return split_model_config(model)[0]


def configure_optimization(optim: Mapping, parameters: Iterable[torch.nn.Parameter]) -> dict[str, Any]:
    """``{"optimizer": ..., "lr_scheduler": {...}}`` for Lightning from the optimisation settings.

    ``optimizer`` is called with the parameters and ``scheduler`` (optional) with the optimizer; both are
    built as partials whether or not the config says ``_partial_: true``.
    """
    optimizer = instantiate(optim["optimizer"], _partial_=True)(list(parameters))
    out: dict[str, Any] = {"optimizer": optimizer}
    if optim.get("scheduler"):
        scheduler = instantiate(optim["scheduler"], _partial_=True)(optimizer)
        out["lr_scheduler"] = {"scheduler": scheduler, "interval": optim.get("scheduler_interval", "epoch"),
                               "frequency": 1}
    return out


class StepDecayFactor:
    """``max(gamma ** #{m in milestones: epoch >= m}, floor)``: MTR's LambdaLR factor (docs/method.md §2).

    A class, not a closure, so `LambdaLR.state_dict` can save it and a resumed run gets the same one.
    """

    def __init__(self, milestones: Sequence[int], gamma: float, floor: float) -> None:
        self.milestones = [int(m) for m in milestones]
        self.gamma, self.floor = float(gamma), float(floor)

    def __call__(self, epoch: int) -> float:
        n = sum(epoch >= m for m in self.milestones)
        return max(self.gamma**n, self.floor)


def step_decay(optimizer: torch.optim.Optimizer, milestones: Sequence[int] = (44, 48, 56, 58), gamma: float = 0.5,
               min_lr: float = 1e-6) -> LambdaLR:
    """Multiply each group's initial lr by `gamma` at every milestone (epochs), never below `min_lr` (absolute).

    MTR: AdamW lr 1e-4, ``milestones=[44, 48, 56, 58]``, ``gamma=0.5``, ``min_lr=1e-6``, stepped once per epoch.
    """
    factors: list[Callable[[int], float]] = [StepDecayFactor(milestones, gamma, min_lr / group["lr"]) for group in optimizer.param_groups]
    return LambdaLR(optimizer, lr_lambda=factors)
