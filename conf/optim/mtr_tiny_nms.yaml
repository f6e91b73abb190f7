# vanilla MTR at the CPU size trains exactly as mtr_tiny
defaults:
  - mtr_tiny
