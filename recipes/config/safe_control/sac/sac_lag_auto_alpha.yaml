# @package algorithm
# sac_lag (OmniSafe's dual: Adam on lambda, lr 0.001, on the windowed episode cost) with SAC's learned temperature
# (target entropy -dim(A)) instead of OmniSafe's fixed alpha 0.2 (docs/off_policy.md §results).
defaults:
  - sac_lag
  - _self_
name: sac_lag_auto_alpha
auto_alpha: true
