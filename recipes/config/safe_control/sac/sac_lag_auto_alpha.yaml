# @package algorithm
# SAC-Lagrangian with OmniSafe's dual (Adam on lambda, lr 0.001, on the windowed episode cost) and SAC's learned
# temperature (target entropy -dim(A)) instead of OmniSafe's fixed alpha 0.2 (docs/off_policy.md §results).
name: sac_lag_auto_alpha
auto_alpha: true
dual:
  rule: optimizer
  optimizer: adam
  lr: 1.0e-3
