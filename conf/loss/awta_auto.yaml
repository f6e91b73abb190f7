# aWTA with the paper's temperature rule (docs/method.md §1): T0 = the hypotheses' mean ADE over the first
# training batches, then exponential cooling that reaches T_end = 0.1 m at half the run, whatever its length,
# so that the hypotheses separate (around T ~ 1 m) with half the run left to fit them. The default of
# `python train.py`; `loss=awta` keeps the official fixed schedule (T0 = 10 m, rho = 0.834 per epoch).
defaults:
  - awta
  - _self_
T0: auto
T0_auto_batches: 50
cool_by: 0.5
T_end: 0.1
