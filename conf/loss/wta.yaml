# Winner-Takes-All: q = 1 on k* = argmin_k D (ties to the first index) (docs/method.md §1).
# With assign=anchor this is vanilla MTR's positive index (nearest intention point to the GT endpoint).
defaults:
  - _base
  - _self_
method: wta
weighting:
  _target_: unitraj_awta.losses.methods.WTA
