"""The WTA family of multi-hypothesis objectives (WTA, RWTA, EWTA, DAC, annealed WTA) and their schedules."""

from unitraj_awta.losses import regression, schedules
from unitraj_awta.losses.objective import MultiHypothesisLoss, assignment_distance, dense_future_loss
from unitraj_awta.losses.schedules import Progress
from unitraj_awta.losses.weighting import METHODS, dac_partition, hypothesis_weights

__all__ = [
    "METHODS",
    "MultiHypothesisLoss",
    "Progress",
    "assignment_distance",
    "dac_partition",
    "dense_future_loss",
    "hypothesis_weights",
    "regression",
    "schedules",
]
