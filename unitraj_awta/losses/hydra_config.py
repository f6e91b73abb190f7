"""The ``loss`` group of the Hydra config (conf/loss/*.yaml) -> a `MultiHypothesisLoss`.

A loss file holds the objective's settings (``assign``, ``regression``, the ``*_weight``s, ...: shared in
``conf/loss/_base.yaml``), the method's label ``method`` and its knobs (``T0``, ``rho``, ``eps``, ...), and a
``weighting`` node that names the method's class and reads the knobs by interpolation::

    method: awta
    T0: 10.0
    weighting:
      _target_: unitraj_awta.losses.methods.AnnealedWTA
      T0: ${..T0}

so that a sweep stays ``loss.T0=5,10,20``. `objective_config` drops those top-level copies (the weighting
holds them) and the label, which `build_objective` checks against the class's ``name``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hydra.utils import instantiate

from unitraj_awta.losses.objective import MultiHypothesisLoss


def objective_config(loss: Mapping[str, Any]) -> tuple[dict[str, Any], str | None]:
    """(the `MultiHypothesisLoss` config, the ``method`` label or None) of a resolved ``loss`` group.

    A top-level key that the ``weighting`` node repeats is the method's knob, left out of the objective;
    the two must agree (a ``loss.weighting.T0=...`` override is refused: set ``loss.T0``).
    """
    cfg = dict(loss)
    weighting = cfg.get("weighting")
    if not isinstance(weighting, Mapping) or "_target_" not in weighting:
        raise ValueError("loss.weighting must name the method's class (_target_: unitraj_awta.losses.methods...), "
                         f"got {weighting!r}; see conf/loss/*.yaml")
    label = cfg.pop("method", None)
    for key in [k for k in cfg if k in weighting and k != "_target_"]:
        if cfg[key] != weighting[key]:
            raise ValueError(f"loss.{key}={cfg[key]!r} but loss.weighting.{key}={weighting[key]!r}: the weighting "
                             f"reads loss.{key}; set that one")
        del cfg[key]
    return cfg, None if label is None else str(label)


def build_objective(loss: Mapping[str, Any]) -> MultiHypothesisLoss:
    """The objective of a resolved ``loss`` group (plain containers, interpolations resolved)."""
    cfg, label = objective_config(loss)
    objective = instantiate(cfg)
    if not isinstance(objective, MultiHypothesisLoss):
        raise TypeError(f"loss._target_ must build a MultiHypothesisLoss, got {type(objective).__name__}")
    name = getattr(objective.weighting, "name", None)
    if label is not None and label != name:
        raise ValueError(f"loss.method={label!r} but loss.weighting is {type(objective.weighting).__name__} "
                         f"({name!r}); choose the method with loss=<file of conf/loss>")
    return objective
