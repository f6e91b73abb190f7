"""Learning-rate schedules that torch does not ship, built like torch's (`optimizer` first, `_target_`-able)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch.optim.lr_scheduler import LambdaLR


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
