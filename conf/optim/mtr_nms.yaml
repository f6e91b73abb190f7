# vanilla MTR (64 queries + NMS) trains exactly as MTR
defaults:
  - mtr
