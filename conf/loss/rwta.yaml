# Relaxed WTA: 1 - eps on the winner, eps / (K - 1) on every other hypothesis (K = 6: 0.95 / 0.01).
_target_: unitraj_awta.losses.objective.MultiHypothesisLoss
method: rwta
eps: 0.05
assign: ade
use_last: true
regression: nll       # per-hypothesis loss weighted by q: nll (GMM NLL, docs/method.md §2) | l2 | squared_l2
reg_weight: 1.0
vel_weight: 0.5       # velocity L1, used only when the prediction has 7 channels (MTR)
cls_weight: 1.0
cls_reduction: mean   # mean | sum (sum over the device batch = the MTR/UniTraj code; set by experiments)
dense_weight: 1.0     # MTR dense-future term, used only when the model predicts it
