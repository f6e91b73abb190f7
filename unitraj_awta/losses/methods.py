"""The WTA family's weighting methods: q[b, k] from the detached assignment cost D[b, k] (docs/method.md §1).

One class per method (Table I of the paper): `WTA`, `RelaxedWTA`, `EvolvingWTA`, `DivideAndConquerWTA` and
`AnnealedWTA`. A method owns

- its **schedule**: `schedule_values(progress, K)`, the values its weights use at that point of training
  (aWTA's ``temperature``, EWTA's ``top_n``, DAC's ``depth``; nothing for WTA / RWTA), which the training
  module also logs (``train/<key>`` and the history's columns) as they come;
- its **weights**: `weights(D, values)`, a pure function of the cost and those values.

Schedules are pure functions of the `Progress` (`schedules`), so a resumed run continues exactly. aWTA's
``T0=auto`` / ``cool_by`` is the one state a method measures from the run (`AutoTemperature`); the
base-class hooks `start`, `observe`, `state_dict` / `load_state_dict` let the training module drive and
checkpoint it without knowing which method it runs.

Adding a method is one subclass (here or in any importable module) and one file in ``conf/loss/`` naming it
under ``weighting._target_``; nothing is registered anywhere.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache
from typing import Any, ClassVar

import torch

from unitraj_awta.losses import schedules
from unitraj_awta.losses.auto_temperature import PLACEHOLDER_T0, AutoTemperature
from unitraj_awta.losses.schedules import Progress

Tensor = torch.Tensor
#: schedule values by name (``{"temperature": 8.34}``); ints (``top_n``, ``depth``) are numbers too
ScheduleValues = dict[str, float]
#: sums a tensor over the processes (DDP); identity on one process
Reduce = Callable[[Tensor], Tensor]


def check_choice(name: str, value: str, allowed: Sequence[str]) -> None:
    """ValueError naming `name` unless `value` is one of `allowed`."""
    if value not in allowed:
        raise ValueError(f"{name}={value!r}; expected one of {tuple(allowed)}")


def as_cost(dist: Tensor) -> Tensor:
    """The [B, K] assignment cost, detached, in full precision (float32 at least, also under autocast)."""
    if dist.dim() != 2:
        raise ValueError(f"dist must be [B, K], got shape {tuple(dist.shape)}")
    d = dist.detach()
    if not d.is_floating_point() or d.dtype in (torch.float16, torch.bfloat16):
        d = d.float()
    return d


def _needs(method: Weighting, values: Mapping[str, float] | None, key: str) -> float:
    if values is None or key not in values:
        raise ValueError(f"{type(method).__name__} needs values[{key!r}] (from its schedule_values)")
    return values[key]


def _needs_progress(method: Weighting, progress: Progress | None) -> Progress:
    if progress is None:
        raise ValueError(f"method {method.name!r} has a schedule and needs a Progress")
    return progress


class Weighting(ABC):
    """A WTA-family weighting: ``q = weights(D, schedule_values(progress, K))``.

    Attributes:
        name: the short name of the method (``loss.method`` of its config, checked against the class).
    """

    name: ClassVar[str]

    def schedule_values(self, progress: Progress | None, num_modes: int) -> ScheduleValues:
        """The schedule values at `progress` for `num_modes` hypotheses; {} for a method without schedule."""
        return {}

    @abstractmethod
    def weights(self, dist: Tensor, values: Mapping[str, float] | None = None) -> Tensor:
        """Weights of the K hypotheses of each sample.

        Args:
            dist: [B, K] finite per-hypothesis assignment cost (e.g. ADE in metres); detached here.
            values: what `schedule_values` gave for this step (methods without schedule ignore it).

        Returns:
            q: [B, K], rows summing to 1, no gradient, dtype of `dist` (float32 at least).
        """

    # ------------------------------------------------ values measured from the run (aWTA's T0=auto)
    def start(self, progress: Progress) -> None:
        """Training starts (or resumes) at `progress`, whose ``max_epochs`` / ``max_steps`` are the run's length."""
        return None

    @property
    def observing(self) -> bool:
        """Whether the next training batch should be passed to `observe` (its ADE is computed only then)."""
        return False

    def observe(self, ade: Tensor, valid: Tensor, reduce: Reduce | None = None) -> dict[str, float]:
        """One training batch, before its loss: ``ade`` [B, K] the detached ADE of each hypothesis (metres),
        ``valid`` [B] the samples with a valid future step. Returns values to log (``train/<key>``)."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint must hold for a resumed run to continue exactly ({}: nothing)."""
        return {}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore what `state_dict` gave (a method without state ignores it)."""
        return None

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"


class WTA(Weighting):
    """Winner-Takes-All: q = 1 on k* = argmin_k D (ties to the first index). With ``loss.assign=anchor``
    this is vanilla MTR's positive index (the intention point nearest to the GT endpoint)."""

    name = "wta"

    def weights(self, dist: Tensor, values: Mapping[str, float] | None = None) -> Tensor:
        d = as_cost(dist)
        return torch.zeros_like(d).scatter_(-1, d.argmin(dim=-1)[:, None], 1.0)


class RelaxedWTA(Weighting):
    """Relaxed WTA: 1 - eps on the winner (ties to the first index), eps / (K - 1) on every other hypothesis
    (K = 6, eps = 0.05: 0.95 / 0.01); K = 1 gets 1.

    Args:
        eps: in [0, 1].
    """

    name = "rwta"

    def __init__(self, eps: float = 0.05) -> None:
        if not 0 <= float(eps) <= 1:
            raise ValueError(f"rwta needs eps in [0, 1], got {eps}")
        self.eps = float(eps)

    def weights(self, dist: Tensor, values: Mapping[str, float] | None = None) -> Tensor:
        d = as_cost(dist)
        K = d.shape[1]
        if K == 1:
            return torch.ones_like(d)
        q = torch.full_like(d, self.eps / (K - 1))
        return q.scatter_(-1, d.argmin(dim=-1)[:, None], 1.0 - self.eps)


class _Staged(Weighting):
    """A method whose schedule advances in stages (EWTA's n, DAC's depth): one schedule value,
    ``stage_key``, given by ``stage_schedule(progress, K, stage_epochs=..., unit=...)`` (see `schedules`).

    Args:
        stage_epochs: stage length in `schedule_unit`; None splits ``Progress.max_epochs`` evenly into the
            stages (epoch units only).
        schedule_unit: ``epoch``, ``fractional_epoch`` or ``step`` (see `schedules`).
    """

    stage_key: ClassVar[str]
    stage_schedule: ClassVar[Callable[..., int]]

    def __init__(self, stage_epochs: float | None = None, schedule_unit: str = "epoch") -> None:
        check_choice("schedule_unit", schedule_unit, schedules.UNITS)
        self.stage_epochs = None if stage_epochs is None else float(stage_epochs)
        self.schedule_unit = schedule_unit

    def schedule_values(self, progress: Progress | None, num_modes: int) -> ScheduleValues:
        stage = type(self).stage_schedule(_needs_progress(self, progress), num_modes, stage_epochs=self.stage_epochs,
                                          unit=self.schedule_unit)
        return {self.stage_key: stage}


class EvolvingWTA(_Staged):
    """Evolving WTA: 1/n on the n best hypotheses (ties to the lowest index), n = K, K//2, ..., 1
    (K = 6: 6, 3, 1), one stage per ``stage_epochs``. Schedule value: ``top_n``."""

    name = "ewta"
    stage_key = "top_n"
    stage_schedule = staticmethod(schedules.ewta_top_n)

    def weights(self, dist: Tensor, values: Mapping[str, float] | None = None) -> Tensor:
        d = as_cost(dist)
        n = min(max(int(_needs(self, values, "top_n")), 1), d.shape[1])
        order = torch.sort(d, dim=-1, stable=True).indices[:, :n]  # stable: ties to the lowest index
        return torch.zeros_like(d).scatter_(-1, order, 1.0 / n)


@lru_cache(maxsize=256)
def dac_partition(num_modes: int, depth: int) -> tuple[tuple[int, ...], ...]:
    """DAC's partition P(depth) of ``range(num_modes)``: every set is halved `depth` times, recursively.

    The first half of a set of n indices gets ceil(n / 2); a singleton stays as it is. At K = 6:
    d0 {0..5}; d1 {0,1,2}{3,4,5}; d2 {0,1}{2}{3,4}{5}; d3 singletons.
    """
    if num_modes < 1 or depth < 0:
        raise ValueError(f"need num_modes >= 1 and depth >= 0, got {num_modes}, {depth}")
    sets: list[tuple[int, ...]] = [tuple(range(num_modes))]
    for _ in range(depth):
        nxt: list[tuple[int, ...]] = []
        for s in sets:
            if len(s) == 1:
                nxt.append(s)
            else:
                h = (len(s) + 1) // 2
                nxt += [s[:h], s[h:]]
        if len(nxt) == len(sets):  # all singletons: deeper levels change nothing
            break
        sets = nxt
    return tuple(sets)


def _dac_groups(num_modes: int, depth: int, device: torch.device) -> Tensor:
    """[K] long: the index of the set of `dac_partition` that holds each hypothesis."""
    groups = [0] * num_modes
    for g, s in enumerate(dac_partition(num_modes, depth)):
        for k in s:
            groups[k] = g
    return torch.tensor(groups, dtype=torch.long, device=device)


class DivideAndConquerWTA(_Staged):
    """Divide-and-conquer WTA: uniform weight on the set of `dac_partition` at depth d that holds the
    winner (ties to the first index); d = 0, 1, ..., ceil(log2 K) (K = 6: 0..3), one stage per
    ``stage_epochs``. Schedule value: ``depth``."""

    name = "dac"
    stage_key = "depth"
    stage_schedule = staticmethod(schedules.dac_depth)

    def weights(self, dist: Tensor, values: Mapping[str, float] | None = None) -> Tensor:
        d = as_cost(dist)
        depth = _needs(self, values, "depth")
        if depth < 0:
            raise ValueError(f"dac needs depth >= 0, got {depth}")
        groups = _dac_groups(d.shape[1], int(depth), d.device)  # [K]
        member = (groups[None, :] == groups[d.argmin(dim=-1)][:, None]).to(d.dtype)  # [B, K]: the winner's set
        return member / member.sum(dim=-1, keepdim=True)


class AnnealedWTA(Weighting):
    """Annealed WTA: q = softmax(-D / T(t)) over the K hypotheses; T = inf gives uniform weights, ties split
    equally; at T = 1e-8 it is exactly WTA unless two costs are within ~1e-6 (exp underflows to 0 exactly).

    Args:
        T0: initial temperature in the units of D (metres of ADE / FDE), or ``"auto"``: the mean ADE of the
            hypotheses over the first `T0_auto_batches` training batches (`AutoTemperature`).
        rho, schedule, schedule_unit, T_min, linear_end: ``T = max(T0 * rho**t, T_min)`` (``exp``) or
            ``max(T0 * (1 - t / linear_end), T_min)`` (``linear``), t in `schedule_unit` (see `schedules`).
        cool_by: fraction of the run (0, 1]: `rho` (exp) / `linear_end` (linear) are replaced by the values
            for which T reaches `T_end` there (None: as given).
        T_end: the temperature at `cool_by`.
        T0_auto_batches: training batches the ``T0="auto"`` measurement averages.

    Schedule values: ``temperature``; with ``T0="auto"`` or `cool_by` also the ``T0`` and ``rho`` in use.
    """

    name = "awta"

    def __init__(self, T0: float | str = 10.0, rho: float = 0.834, schedule: str = "exp", schedule_unit: str = "epoch",
                 T_min: float = 1e-8, linear_end: float = 100.0, cool_by: float | None = None, T_end: float = 0.1,
                 T0_auto_batches: int = 50) -> None:
        auto = isinstance(T0, str)
        if auto and T0 != "auto":
            raise ValueError(f"loss.T0 must be a number (metres) or 'auto', got {T0!r}")
        check_choice("schedule", schedule, schedules.SCHEDULES)
        check_choice("schedule_unit", schedule_unit, schedules.UNITS)
        self.T0 = PLACEHOLDER_T0 if auto else float(T0)
        self.rho, self.schedule, self.schedule_unit = float(rho), schedule, schedule_unit
        self.T_min, self.linear_end = float(T_min), float(linear_end)
        schedules.temperature(Progress(0, 0), **self._schedule_kw())  # fail at construction, not at the first step
        #: the T0 measurement / cool-by rate, when T0="auto" or cool_by is set
        self._calibration = (AutoTemperature(auto=auto, batches=T0_auto_batches, cool_by=cool_by, T_end=T_end)
                             if auto or cool_by is not None else None)

    def _schedule_kw(self) -> dict[str, Any]:
        return {"T0": self.T0, "rho": self.rho, "schedule": self.schedule, "unit": self.schedule_unit,
                "T_min": self.T_min, "linear_end": self.linear_end}

    def schedule_values(self, progress: Progress | None, num_modes: int) -> ScheduleValues:
        values = {"temperature": schedules.temperature(_needs_progress(self, progress), **self._schedule_kw())}
        if self._calibration is not None:
            values.update(T0=self.T0, rho=self.rho)
        return values

    def weights(self, dist: Tensor, values: Mapping[str, float] | None = None) -> Tensor:
        d = as_cost(dist)
        temperature = _needs(self, values, "temperature")
        if not temperature > 0:
            raise ValueError(f"awta needs a temperature > 0, got {temperature}")
        # Shift by the row minimum first: the winner's logit is exactly 0 and the others are <= 0, so no
        # overflow at T = 1e-8 (others underflow to exactly 0 = WTA) and no NaN at any T; T = inf -> uniform.
        z = (d - d.min(dim=-1, keepdim=True).values) / temperature
        return torch.softmax(-z, dim=-1)

    def start(self, progress: Progress) -> None:
        if self._calibration is not None:
            self._calibration.start(self, progress)

    @property
    def observing(self) -> bool:
        return self._calibration is not None and self._calibration.measuring

    def observe(self, ade: Tensor, valid: Tensor, reduce: Reduce | None = None) -> dict[str, float]:
        mean = None if self._calibration is None else self._calibration.observe(ade, valid, self, reduce)
        return {} if mean is None else {"hypothesis_ade": mean}

    def state_dict(self) -> dict[str, Any]:
        return {} if self._calibration is None else self._calibration.state_dict()

    def __repr__(self) -> str:
        cal = self._calibration
        return super().__repr__() if cal is None else f"{super().__repr__()[:-1]}, calibration={cal!r})"

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if self._calibration is not None:
            self._calibration.load_state_dict(state, self)
