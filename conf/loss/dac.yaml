# Divide-and-conquer WTA: uniform weight on the set of the recursive-halving partition at depth d that
# holds the winner; d = 0, 1, ..., ceil(log2 K) (K = 6: 0..3), one stage per stage_epochs.
defaults:
  - _base
  - _self_
method: dac
stage_epochs: null    # null: trainer.max_epochs split evenly into the stages (in schedule_unit)
schedule_unit: epoch  # epoch | fractional_epoch | step (then stage_epochs counts steps and must be set)
weighting:
  _target_: unitraj_awta.losses.methods.DivideAndConquerWTA
  stage_epochs: ${..stage_epochs}
  schedule_unit: ${..schedule_unit}
