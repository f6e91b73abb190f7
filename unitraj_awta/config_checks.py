"""Checks of a composed training config before anything is built, each naming the key at fault.

Without them a bad value fails late and far from its cause (`model.num_modes=0`: an IndexError in a
min() over modes; `trainer.max_epochs=0`: OneCycleLR's "total_steps ... 0") or, worse, runs silently
wrong (`model.gradient_clip_val=-1` makes torch reverse every gradient; a negative loss weight makes
the optimizer maximise that part of the loss). One small function per concern; `check_train_config`
runs them all.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from unitraj_awta.data.sample_checks import sample_config_problems


class ConfigError(ValueError):
    """A config value that cannot train correctly; the message names the key."""


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def check_gradient_clip(value: Any, key: str = "model.gradient_clip_val") -> None:
    """None / 0 = no clipping; otherwise a finite number > 0 (torch scales by a negative value, i.e.
    turns gradient descent into ascent, without a word)."""
    if value is None:
        return
    v = _number(value)
    if v is None or not math.isfinite(v) or v < 0:
        raise ConfigError(f"{key}={value!r}: must be a finite number >= 0; to disable clipping set "
                          f"{key}=0 (or null)")


def check_loss_weights(loss: Mapping, prefix: str = "loss.") -> None:
    """Every `*_weight` of the loss config is a finite number >= 0 (0 switches that part off)."""
    for key, value in loss.items():
        if not str(key).endswith("_weight"):
            continue
        v = _number(value)
        if v is None or not math.isfinite(v) or v < 0:
            raise ConfigError(f"{prefix}{key}={value!r}: a loss weight must be a finite number >= 0 "
                              f"(0 switches that part off); a negative weight maximises that part")


def check_num_modes(model: Mapping, module: Mapping) -> None:
    """The model decodes at least one hypothesis and the metrics keep at least one."""
    for key, where in (("num_modes", "model"), ("num_queries", "model")):
        if key in model:
            v = model[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{where}.{key}={v!r}: must be an integer >= 1 (hypotheses the model decodes)")
    v = module.get("num_modes", 6)
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ConfigError(f"module.num_modes={v!r}: must be an integer >= 1 (hypotheses kept for the metrics)")


def check_epochs(trainer: Mapping) -> None:
    """`trainer.max_epochs` >= 1, or -1 / null with `trainer.max_steps` > 0."""
    epochs, steps = trainer.get("max_epochs"), trainer.get("max_steps", -1)
    steps_ok = isinstance(steps, int) and not isinstance(steps, bool) and steps > 0
    if epochs is None or epochs == -1:
        if not steps_ok:
            raise ConfigError(f"trainer.max_epochs={epochs!r} needs trainer.max_steps > 0 "
                              f"(got trainer.max_steps={steps!r}); or set trainer.max_epochs >= 1")
        return
    if isinstance(epochs, bool) or not isinstance(epochs, int) or epochs < 1:
        raise ConfigError(f"trainer.max_epochs={epochs!r}: must be an integer >= 1 (epochs to train)")


def check_data_sample(sample: Mapping) -> None:
    """The data's sample config (`data.sample`) can build samples at all."""
    problems = sample_config_problems(sample or {})
    if problems:
        raise ConfigError("invalid sample config: " + "; ".join("data.sample." + p for p in problems))


def check_module_config(model: Mapping, loss: Mapping, optim: Mapping, num_modes: int) -> None:
    """What `ForecastModule` itself is given (also when built without train.py)."""
    check_gradient_clip((optim or {}).get("gradient_clip_val"), "model.gradient_clip_val")
    check_loss_weights(loss or {})
    check_num_modes(model or {}, {"num_modes": num_modes})


def _plain(node: Any) -> Any:
    from omegaconf import DictConfig, OmegaConf

    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else (node or {})


def check_train_config(cfg: Mapping) -> None:
    """All checks of a composed train.yaml (a plain mapping or a DictConfig; only the groups checked
    here are resolved, so it runs before Hydra's run folder exists)."""
    data = cfg.get("data") or {}
    cfg = {key: _plain(cfg.get(key)) for key in ("trainer", "loss", "model", "module")}
    model, trainer = cfg["model"], cfg["trainer"]
    check_gradient_clip(model.get("gradient_clip_val"), "model.gradient_clip_val")
    check_gradient_clip(trainer.get("gradient_clip_val"), "trainer.gradient_clip_val")
    check_loss_weights(cfg.get("loss") or {})
    check_num_modes(cfg.get("model") or {}, cfg.get("module") or {})
    check_epochs(trainer)
    if data.get("sample") is not None:
        check_data_sample(_plain(data.get("sample")))
