"""Schedules of the WTA family: pure functions of the training progress (docs/method.md §1, §7).

Nothing here keeps state. The temperature of aWTA, EWTA's ``top_n`` and DAC's ``depth`` are computed
from a `Progress` (completed epochs, global step) each time, so a resumed run continues with exactly the
schedule it would have had, and a checkpoint needs no schedule buffers.

Time units (``unit``):
    ``"epoch"``            completed epochs, ``t = progress.epoch`` (the official code: epoch ``e`` (0-based)
                           trains with ``T0 * rho**e`` for the whole epoch).
    ``"fractional_epoch"`` ``t = progress.epoch + progress.epoch_fraction`` (varies within an epoch).
    ``"step"``             ``t = progress.step`` (global optimizer steps; the paper's reading, then ``rho``
                           applies per step and stage lengths / ``linear_end`` are counted in steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

UNITS = ("epoch", "fractional_epoch", "step")
SCHEDULES = ("exp", "linear")


@dataclass
class Progress:
    """Where training is. Built by the LightningModule from the trainer for every step.

    Attributes:
        epoch: completed epochs (0 during the first epoch).
        step: global optimizer step.
        epoch_fraction: fraction in [0, 1) of the current epoch done (used by ``unit="fractional_epoch"``).
        max_epochs: planned number of epochs; needed when EWTA / DAC stage lengths are left unset.
        max_steps: planned number of optimizer steps; needed by `run_length` with ``unit="step"``.
    """

    epoch: int
    step: int
    epoch_fraction: float = 0.0
    max_epochs: int | None = None
    max_steps: int | None = None


def progress_time(progress: Progress, unit: str = "epoch") -> float:
    """The schedule time ``t`` of `progress` in `unit` (see the module docstring)."""
    if unit == "epoch":
        return float(progress.epoch)
    if unit == "fractional_epoch":
        return float(progress.epoch) + float(progress.epoch_fraction)
    if unit == "step":
        return float(progress.step)
    raise ValueError(f"unknown schedule unit {unit!r}; expected one of {UNITS}")


def exponential_temperature(t: float, T0: float, rho: float, T_min: float = 1e-8) -> float:
    """``max(T0 * rho**t, T_min)``; `t` may be fractional."""
    if T0 <= 0 or T_min <= 0:
        raise ValueError(f"T0 and T_min must be > 0, got T0={T0}, T_min={T_min}")
    if not 0 < rho <= 1:
        raise ValueError(f"rho must be in (0, 1], got {rho}")
    # rho**t underflows to 0.0 for large t (no exception), and the floor then applies.
    return max(T0 * rho ** max(t, 0.0), T_min)


def linear_temperature(t: float, T0: float, t_end: float = 100.0, T_min: float = 1e-8) -> float:
    """``max(T0 * (1 - t / t_end), T_min)``: reaches the floor at ``t_end`` and stays there.

    The official code hit T = 0 at epoch 100 and went negative after (its clamp never ran, docs/method.md §6.2);
    here the floor is a plain float ``max``, so T is never <= 0.
    """
    if T0 <= 0 or T_min <= 0 or t_end <= 0:
        raise ValueError(f"T0, T_min and t_end must be > 0, got T0={T0}, T_min={T_min}, t_end={t_end}")
    return max(T0 * (1.0 - max(t, 0.0) / t_end), T_min)


def temperature(progress: Progress, *, T0: float, rho: float = 0.834, schedule: str = "exp",
                unit: str = "epoch", T_min: float = 1e-8, linear_end: float = 100.0) -> float:
    """aWTA temperature at `progress` (in units of the assignment distance, e.g. metres of ADE)."""
    t = progress_time(progress, unit)
    if schedule == "exp":
        return exponential_temperature(t, T0, rho, T_min)
    if schedule == "linear":
        return linear_temperature(t, T0, linear_end, T_min)
    raise ValueError(f"unknown temperature schedule {schedule!r}; expected one of {SCHEDULES}")


def run_length(progress: Progress, unit: str = "epoch") -> float:
    """The planned length of the run in `unit`: ``max_epochs`` (epoch units) or ``max_steps`` (step)."""
    if unit not in UNITS:
        raise ValueError(f"unknown schedule unit {unit!r}; expected one of {UNITS}")
    length = progress.max_steps if unit == "step" else progress.max_epochs
    if length is None or length <= 0:
        need = "max_steps (the trainer's estimated optimizer steps)" if unit == "step" else "max_epochs"
        raise ValueError(f"the run's length in {unit!r} units is unknown: Progress.{need} is {length!r}")
    return float(length)


def cooling_rate(T0: float, T_end: float, t_end: float) -> float:
    """The ``rho`` of the exponential schedule with ``T0 * rho**t_end == T_end`` (1.0 if T_end >= T0:
    already cold enough, so no cooling)."""
    if T0 <= 0 or T_end <= 0 or t_end <= 0:
        raise ValueError(f"T0, T_end and t_end must be > 0, got T0={T0}, T_end={T_end}, t_end={t_end}")
    return 1.0 if T_end >= T0 else (T_end / T0) ** (1.0 / t_end)


def cooling_linear_end(T0: float, T_end: float, t_end: float) -> float:
    """The ``linear_end`` of the linear schedule with ``T0 * (1 - t_end / linear_end) == T_end``
    (infinite when T_end >= T0)."""
    if T0 <= 0 or T_end <= 0 or t_end <= 0:
        raise ValueError(f"T0, T_end and t_end must be > 0, got T0={T0}, T_end={T_end}, t_end={t_end}")
    return math.inf if T_end >= T0 else t_end * T0 / (T0 - T_end)


def cool_by_schedule(T0: float, T_end: float, cool_by: float, length: float, schedule: str = "exp") -> dict[str, float]:
    """``{"rho": ...}`` (exp) or ``{"linear_end": ...}`` (linear) such that the temperature reaches `T_end` at
    ``t = cool_by * length``: a run of any length ends cold at the same fraction of its training."""
    if not 0 < cool_by <= 1:
        raise ValueError(f"cool_by is a fraction of the run, in (0, 1]; got {cool_by}")
    t_end = cool_by * length
    if schedule == "exp":
        return {"rho": cooling_rate(T0, T_end, t_end)}
    if schedule == "linear":
        return {"linear_end": cooling_linear_end(T0, T_end, t_end)}
    raise ValueError(f"unknown temperature schedule {schedule!r}; expected one of {SCHEDULES}")


def ewta_top_n_sequence(num_modes: int) -> list[int]:
    """EWTA stages: K, K//2, K//4, ... down to 1 (K = 6: [6, 3, 1]; K = 64: [64, 32, ..., 1])."""
    if num_modes < 1:
        raise ValueError(f"num_modes must be >= 1, got {num_modes}")
    seq = [num_modes]
    while seq[-1] > 1:
        seq.append(seq[-1] // 2)
    return seq


def dac_max_depth(num_modes: int) -> int:
    """``ceil(log2 K)``: the depth at which DAC's recursive halving reaches singletons."""
    if num_modes < 1:
        raise ValueError(f"num_modes must be >= 1, got {num_modes}")
    return (num_modes - 1).bit_length()  # exact integer ceil(log2 K), no float log


def stage_length(progress: Progress, num_stages: int, stage_epochs: float | None, unit: str = "epoch") -> float:
    """Length of one stage in `unit`: `stage_epochs` if given, else ``max_epochs / num_stages``."""
    if stage_epochs is not None:
        if stage_epochs <= 0:
            raise ValueError(f"stage_epochs must be > 0, got {stage_epochs}")
        return float(stage_epochs)
    if unit == "step":
        raise ValueError("stage_epochs=None splits max_epochs into stages, which needs an epoch unit; "
                         "with schedule_unit='step' set stage_epochs (the stage length in steps)")
    if progress.max_epochs is None:
        raise ValueError("stage_epochs=None needs Progress.max_epochs (to split training evenly into "
                         f"{num_stages} stages); set loss.stage_epochs or pass max_epochs")
    return progress.max_epochs / num_stages


def stage_index(t: float, length: float, num_stages: int) -> int:
    """``min(floor(t / length), num_stages - 1)``: the last stage lasts until the end of training."""
    return min(max(int(math.floor(t / length)), 0), num_stages - 1)


def ewta_top_n(progress: Progress, num_modes: int, *, stage_epochs: float | None = None,
               unit: str = "epoch") -> int:
    """EWTA's n at `progress` (one stage of `ewta_top_n_sequence` per `stage_length`)."""
    seq = ewta_top_n_sequence(num_modes)
    length = stage_length(progress, len(seq), stage_epochs, unit)
    return seq[stage_index(progress_time(progress, unit), length, len(seq))]


def dac_depth(progress: Progress, num_modes: int, *, stage_epochs: float | None = None,
              unit: str = "epoch") -> int:
    """DAC's depth d at `progress`: 0, 1, ..., ceil(log2 K), one per stage."""
    num_stages = dac_max_depth(num_modes) + 1
    length = stage_length(progress, num_stages, stage_epochs, unit)
    return stage_index(progress_time(progress, unit), length, num_stages)
