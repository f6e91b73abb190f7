# Relaxed WTA: 1 - eps on the winner, eps / (K - 1) on every other hypothesis (K = 6: 0.95 / 0.01).
defaults:
  - _base
  - _self_
method: rwta
eps: 0.05
weighting:
  _target_: unitraj_awta.losses.methods.RelaxedWTA
  eps: ${..eps}
