# Winner-Takes-All: q = 1 on k* = argmin_k D (ties to the first index) (docs/method.md §1).
# With assign=anchor this is vanilla MTR's positive index (nearest intention point to the GT endpoint).
_target_: unitraj_awta.losses.objective.MultiHypothesisLoss
method: wta
assign: ade           # ade | fde | anchor
use_last: true
regression: nll       # per-hypothesis loss weighted by q: nll (GMM NLL, docs/method.md §2) | l2 | squared_l2
reg_weight: 1.0
vel_weight: 0.5       # velocity L1, used only when the prediction has 7 channels (MTR)
cls_weight: 1.0
cls_reduction: mean   # mean | sum (sum over the device batch = the MTR/UniTraj code; set by experiments)
dense_weight: 1.0     # MTR dense-future term, used only when the model predicts it
