"""Validation of a sample config before any work is done: each bad value is named by its key.

A sample config with, e.g., `max_agents=0` or `max_points=-3` would make the sample builder fail on
every scene (an IndexError deep inside it) and write an empty cache; checking the values up front
turns that into one error that names the key, the value and what it must be.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, is_dataclass
from typing import Any

from unitraj_awta.scene import ObjectType


class SampleConfigError(ValueError):
    """A sample config value that no sample can be built with."""


def _at_least(minimum: int, why: str):
    def check(value: Any) -> str | None:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            return f"must be an integer >= {minimum} ({why})"
        return None
    return check


def _positive_number(value: Any) -> str | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        return "must be a finite number > 0"
    return None


def _non_negative_number(value: Any) -> str | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        return "must be a finite number >= 0"
    return None


def _ratio(value: Any) -> str | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        return "must be a number in [0, 1]"
    return None


def _current_frame(value: Any) -> str | None:
    if value is None:
        return None
    return _at_least(0, "a frame index; null = the dataset's own")(value)


def _center_offset(value: Any) -> str | None:
    try:
        ok = len(value) == 2 and all(math.isfinite(float(v)) for v in value)
    except (TypeError, ValueError):
        ok = False
    return None if ok else "must be two finite numbers (x, y) in metres"


def _object_types(value: Any) -> str | None:
    names = [value] if isinstance(value, str) else list(value) if value is not None else []
    if not names:
        return f"must name at least one object type of {[t.name for t in ObjectType]}"
    unknown = [n for n in names if n not in ObjectType.__members__]
    if unknown:
        return f"unknown object type(s) {unknown}; choose from {[t.name for t in ObjectType]}"
    return None


#: key -> check(value) -> reason or None. Keys not listed here (added by other parts) are not checked.
CHECKS = {
    "past_len": _at_least(1, "frames of history including the current one"),
    "future_len": _at_least(1, "frames to predict"),
    "current_frame": _current_frame,
    "max_agents": _at_least(1, "the predicted agent itself is agent 0"),
    "max_polylines": _at_least(1, "map segments per sample"),
    "max_points": _at_least(2, "points per map segment: a segment needs two ends"),
    "point_spacing": _positive_number,
    "map_range": _positive_number,
    "center_offset": _center_offset,
    "object_types": _object_types,
    "min_valid_ratio": _ratio,
    "min_vehicle_motion": _non_negative_number,
}


def sample_config_problems(cfg: Any) -> list[str]:
    """Every problem of a sample config (a `SampleConfig`, dataclass or mapping), as 'key=value: reason'."""
    values = asdict(cfg) if is_dataclass(cfg) and not isinstance(cfg, type) else dict(cfg) if isinstance(cfg, Mapping) else None
    if values is None:
        return [f"a sample config must be a mapping, got {type(cfg).__name__}"]
    problems = []
    for key, check in CHECKS.items():
        if key in values:
            reason = check(values[key])
            if reason:
                problems.append(f"{key}={values[key]!r}: {reason}")
    return problems


def check_sample_config(cfg: Any, prefix: str = "sample config key ") -> None:
    """Raise `SampleConfigError` naming every bad key (with `prefix`, e.g. "data.sample.") of `cfg`."""
    problems = sample_config_problems(cfg)
    if problems:
        raise SampleConfigError("invalid sample config: " + "; ".join(prefix + p for p in problems))
