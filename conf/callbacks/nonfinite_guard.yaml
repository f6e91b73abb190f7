# stop at a NaN / inf loss or gradient, naming the step and the batch's samples
nonfinite_guard:
  _target_: unitraj_awta.guards.NonFiniteGuard
