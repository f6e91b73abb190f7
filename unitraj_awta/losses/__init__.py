"""The WTA family of multi-hypothesis objectives (WTA, RWTA, EWTA, DAC, annealed WTA) and their schedules.

`methods` holds one class per method (its weights and its schedule), `objective` the loss they weight,
`regression` / `gaussian_kernels` the per-hypothesis terms, `schedules` the pure schedule functions,
`auto_temperature` aWTA's T0 measured from the run and `hydra_config` the ``loss`` group of the config.
"""

from unitraj_awta.losses import regression, schedules
from unitraj_awta.losses.methods import (
    WTA,
    AnnealedWTA,
    DivideAndConquerWTA,
    EvolvingWTA,
    RelaxedWTA,
    Weighting,
    dac_partition,
)
from unitraj_awta.losses.objective import MultiHypothesisLoss, assignment_distance, dense_future_loss
from unitraj_awta.losses.schedules import Progress

__all__ = [
    "WTA",
    "AnnealedWTA",
    "DivideAndConquerWTA",
    "EvolvingWTA",
    "MultiHypothesisLoss",
    "Progress",
    "RelaxedWTA",
    "Weighting",
    "assignment_distance",
    "dac_partition",
    "dense_future_loss",
    "regression",
    "schedules",
]
