"""unitraj-awta: multi-hypothesis motion forecasting with the annealed Winner-Takes-All family."""

__version__ = "0.1.0"
