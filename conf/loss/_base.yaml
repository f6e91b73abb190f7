# The objective's settings, shared by every method: each conf/loss/<method>.yaml starts from this file and
# adds `method` (its label), the method's knobs and the `weighting` node (the method's class, reading the
# knobs as ${..key}), so that `loss.T0=5` or `loss.eps=0.1` stay short (unitraj_awta/losses/hydra_config.py).
_target_: unitraj_awta.losses.objective.MultiHypothesisLoss
assign: ade           # ade | fde (last valid step) | anchor (vanilla MTR, with loss=wta) — D is detached
use_last: true        # q and k* from the last decoder layer, reused for all layers (MTR)
regression: nll       # per-hypothesis loss weighted by q: nll (GMM NLL, docs/method.md §2) | l2 | squared_l2
reg_weight: 1.0
vel_weight: 0.5       # velocity L1, used only when the prediction has 7 channels (MTR)
cls_weight: 1.0
cls_reduction: mean   # mean | sum (sum over the device batch = the MTR/UniTraj code; set by experiments)
dense_weight: 1.0     # MTR dense-future term, used only when the model predicts it
