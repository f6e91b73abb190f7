# Divide-and-conquer WTA: uniform weight on the set of the recursive-halving partition at depth d that
# holds the winner; d = 0, 1, ..., ceil(log2 K) (K = 6: 0..3), one stage per stage_epochs.
_target_: unitraj_awta.losses.objective.MultiHypothesisLoss
method: dac
stage_epochs: null    # null: trainer.max_epochs split evenly into the stages (in schedule_unit)
schedule_unit: epoch  # epoch | fractional_epoch | step (then stage_epochs counts steps and must be set)
assign: ade
use_last: true
regression: nll       # per-hypothesis loss weighted by q: nll (GMM NLL, docs/method.md §2) | l2 | squared_l2
reg_weight: 1.0
vel_weight: 0.5       # velocity L1, used only when the prediction has 7 channels (MTR)
cls_weight: 1.0
cls_reduction: mean   # mean | sum (sum over the device batch = the MTR/UniTraj code; set by experiments)
dense_weight: 1.0     # MTR dense-future term, used only when the model predicts it
