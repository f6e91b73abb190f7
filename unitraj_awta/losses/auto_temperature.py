"""aWTA's temperature set from the run itself: ``loss.T0=auto`` and ``loss.cool_by`` (docs/method.md §1).

``T0=auto`` is the paper's rule, T0 of the order of the distance between the predictions and the ground
truth: T0 = the mean ADE of the K hypotheses over the first ``T0_auto_batches`` training batches (per
batch: the mean of ``D[b, k]`` over the valid samples and all k, summed over the processes; then the mean
over the batches). While those batches train, T0 is the running mean of the batches seen so far
(the current one included), so the loss never needs a guess.

``cool_by=f`` (with ``T_end``) replaces ``rho`` (exp) or ``linear_end`` (linear) by the value for which
``T`` reaches ``T_end`` at a fraction ``f`` of the run's planned length in ``schedule_unit``
(``trainer.max_epochs`` in epoch units, the trainer's estimated optimizer steps in step units), from
T0 (given or measured): a run of any budget then ends cold at the same point of its training.

The schedule stays a pure function (`unitraj_awta.losses.schedules`); this object only holds the
measured state, which `AnnealedWTA` (its owner) hands to the training module's checkpoints, so a resumed
run continues with the same T0 (and, mid-measurement, the same running sums).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Protocol

import torch

from unitraj_awta.losses import schedules

Tensor = torch.Tensor

#: T0 the aWTA weighting holds before anything is measured (replaced at the first training batch)
PLACEHOLDER_T0 = 1.0


class Annealed(Protocol):
    """What this object reads and sets on its `AnnealedWTA`."""

    T0: float
    rho: float
    linear_end: float
    schedule: str
    schedule_unit: str


class AutoTemperature:
    """Measured T0 and the cool-by rate of an aWTA weighting.

    Args:
        auto: measure T0 (``loss.T0=auto``).
        batches: how many training batches the measurement averages.
        cool_by: fraction of the run by which T reaches `T_end` (None: keep the configured rho / linear_end).
        T_end: the temperature at `cool_by` (metres, like T0).
    """

    def __init__(self, auto: bool = False, batches: int = 50, cool_by: float | None = None,
                 T_end: float = 0.1) -> None:
        if auto and int(batches) < 1:
            raise ValueError(f"loss.T0_auto_batches must be >= 1, got {batches}")
        if cool_by is not None and not 0 < float(cool_by) <= 1:
            raise ValueError(f"loss.cool_by is a fraction of the run, in (0, 1]; got {cool_by}")
        if float(T_end) <= 0:
            raise ValueError(f"loss.T_end must be > 0, got {T_end}")
        self.auto, self.batches = bool(auto), int(batches)
        self.cool_by = None if cool_by is None else float(cool_by)
        self.T_end = float(T_end)
        self.ade_sum = 0.0  # sum over the measured batches of their mean ADE
        self.seen = 0  # batches measured
        self.length: float | None = None  # the run's length in the schedule's unit (set at train start)

    def __repr__(self) -> str:
        return (f"AutoTemperature(auto={self.auto}, batches={self.batches}, cool_by={self.cool_by}, "
                f"T_end={self.T_end}, seen={self.seen})")

    @property
    def measuring(self) -> bool:
        return self.auto and self.seen < self.batches

    @property
    def T0(self) -> float | None:
        """The measured T0 (the running mean while measuring); None before the first batch."""
        return self.ade_sum / self.seen if self.auto and self.seen else None

    def start(self, method: Annealed, progress: schedules.Progress) -> None:
        """At the start (or resume) of training: the run's length, and the method's schedule from it."""
        if self.cool_by is not None:
            self.length = schedules.run_length(progress, method.schedule_unit)
        self.apply(method)

    def apply(self, method: Annealed) -> None:
        """Set the method's T0 (measured) and rho / linear_end (cool_by)."""
        if self.T0 is not None:
            method.T0 = self.T0
        if self.cool_by is not None and self.length is not None:
            for key, value in schedules.cool_by_schedule(method.T0, self.T_end, self.cool_by, self.length,
                                                         method.schedule).items():
                setattr(method, key, value)

    def observe(self, ade: Tensor, valid: Tensor, method: Annealed,
                reduce: Callable[[Tensor], Tensor] | None = None) -> float | None:
        """Add one training batch to the measurement (no-op once done) and update the method.

        Args:
            ade: [B, K] the detached ADE of each hypothesis of the batch (metres).
            valid: [B] bool, the samples with a valid future step (the others are not part of the mean).
            reduce: sums a tensor over the processes (DDP); None on one process.

        Returns:
            the batch's mean ADE (metres) when it was measured, else None.
        """
        if not self.measuring:
            return None
        D = ade.detach()
        stats = torch.stack([torch.where(valid[:, None], D, D.new_zeros(())).sum(),
                             valid.sum().to(D.dtype) * D.shape[1]]).double()
        if reduce is not None:
            stats = reduce(stats)
        total, count = (float(v) for v in stats.cpu())
        if count == 0:  # no valid sample anywhere: the batch tells nothing, it is not counted
            return None
        mean = total / count
        if not math.isfinite(mean):
            # a non-finite ADE means absurd targets or predictions: T0 would overflow and rho become 0
            raise FloatingPointError(f"loss.T0=auto: the mean ADE of training batch {self.seen} is {mean} "
                                     f"(non-finite targets or predictions?); check the cache's coordinates "
                                     f"or set a numeric loss.T0")
        self.ade_sum += mean
        self.seen += 1
        self.apply(method)
        return mean

    def state_dict(self) -> dict[str, float | int]:
        return {"ade_sum": self.ade_sum, "seen": self.seen}

    def load_state_dict(self, state: Mapping[str, float | int], method: Annealed | None = None) -> None:
        self.ade_sum, self.seen = float(state["ade_sum"]), int(state["seen"])
        if method is not None:
            self.apply(method)
