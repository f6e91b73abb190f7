# Annealed Winner-Takes-All: q = softmax(-D / T(t)) over the K hypotheses (docs/method.md §1).
# T0 (and T) are in metres of ADE: the units of the assignment distance D (metres of FDE with assign=fde).
# T(t) = max(T0 * rho^t, T_min) (exp) or max(T0 * (1 - t / linear_end), T_min) (linear, never <= 0).
# Dataset/model values (e.g. Wayformer AV2 T0=12 rho=0.89) are set by experiment configs.
defaults:
  - _base
  - _self_
method: awta
T0: 10.0              # metres of ADE, or auto: the mean ADE of the hypotheses over the first T0_auto_batches
rho: 0.834
T0_auto_batches: 50   # T0=auto only: training batches averaged (T0 is their running mean meanwhile)
cool_by: null         # fraction of the run (0, 1]: rho (exp) / linear_end (linear) such that T = T_end there
T_end: 0.1            # cool_by only: the temperature reached at cool_by (metres)
schedule: exp         # exp | linear
schedule_unit: epoch  # epoch (completed epochs, the official code) | fractional_epoch | step
T_min: 1.0e-8
linear_end: 100       # linear schedule reaches T_min at t = linear_end (in schedule_unit)
weighting:
  _target_: unitraj_awta.losses.methods.AnnealedWTA
  T0: ${..T0}
  rho: ${..rho}
  T0_auto_batches: ${..T0_auto_batches}
  cool_by: ${..cool_by}
  T_end: ${..T_end}
  schedule: ${..schedule}
  schedule_unit: ${..schedule_unit}
  T_min: ${..T_min}
  linear_end: ${..linear_end}
