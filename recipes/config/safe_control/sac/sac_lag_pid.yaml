# @package algorithm
# SAC-Lagrangian with PID control of lambda (OmniSafe's CPPOPID gains), one dual step per iteration.
name: sac_lag_pid
dual_steps: per_iteration
dual:
  rule: pid
  k_p: 0.1
  k_i: 0.01
  k_d: 0.01
  d_delay: 10
  p_ema: 0.95
  d_ema: 0.95
