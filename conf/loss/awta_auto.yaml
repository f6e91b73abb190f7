# aWTA with the paper's temperature rule (docs/method.md §1): T0 = the hypotheses' mean ADE over the first
# training batches, then exponential cooling that reaches T_end = 0.1 m at half the run, whatever its length,
# so that the hypotheses separate (around T ~ 1 m) with half the run left to fit them. T follows the
# fractional epoch (every step), not the official whole epochs: over a 10-epoch run whole epochs drop T by
# 2.7x at a time and the default run ends at 9.7 m minFDE6 instead of 8.5 m (docs/method.md §7.2). The
# default of `python train.py`; `loss=awta` keeps the official fixed schedule (T0 = 10 m, rho = 0.834 per epoch).
defaults:
  - awta
  - _self_
T0: auto
T0_auto_batches: 50
cool_by: 0.5
T_end: 0.1
schedule_unit: fractional_epoch
