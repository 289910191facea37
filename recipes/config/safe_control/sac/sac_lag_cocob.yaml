# @package algorithm
# SAC-Lagrangian with a learning-rate-free dual: COCOB on lambda, the projected bettor (docs/algorithms.md §CBP),
# one dual step per iteration.
name: sac_lag_cocob
dual_steps: per_iteration
dual:
  rule: cocob
  alpha: 5.0
  faithful: false
  projected: true
