# Annealed Winner-Takes-All: q = softmax(-D / T(t)) over the K hypotheses (docs/method.md §1).
# T0 (and T) are in metres of ADE: the units of the assignment distance D (metres of FDE with assign=fde).
# T(t) = max(T0 * rho^t, T_min) (exp) or max(T0 * (1 - t / linear_end), T_min) (linear, never <= 0).
# Dataset/model values (e.g. Wayformer AV2 T0=12 rho=0.89) are set by experiment configs.
_target_: unitraj_awta.losses.objective.MultiHypothesisLoss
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
assign: ade           # ade | fde (last valid step) — D is detached
use_last: true        # q and k* from the last decoder layer, reused for all layers (MTR)
regression: nll       # per-hypothesis loss weighted by q: nll (GMM NLL, docs/method.md §2) | l2 | squared_l2
reg_weight: 1.0
vel_weight: 0.5       # velocity L1, used only when the prediction has 7 channels (MTR)
cls_weight: 1.0
cls_reduction: mean   # mean | sum (sum over the device batch = the MTR/UniTraj code; set by experiments)
dense_weight: 1.0     # MTR dense-future term, used only when the model predicts it
