# Evolving WTA: 1/n on the n best hypotheses, n = K, K//2, ..., 1 (K = 6: 6, 3, 1), one stage per stage_epochs.
defaults:
  - _base
  - _self_
method: ewta
stage_epochs: null    # null: trainer.max_epochs split evenly into the stages (in schedule_unit)
schedule_unit: epoch  # epoch | fractional_epoch | step (then stage_epochs counts steps and must be set)
weighting:
  _target_: unitraj_awta.losses.methods.EvolvingWTA
  stage_epochs: ${..stage_epochs}
  schedule_unit: ${..schedule_unit}
