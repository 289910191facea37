# CPPO-PID: ClipPPOLoss with the PID Lagrangian (Stooke et al. 2020; OmniSafe CPPOPID defaults).
defaults:
  - neural_base
  - _self_
primal:
  loss: ppo_clip
  clip_epsilon: 0.2
  entropy_coeff: 0.0
actor_optimizer:
  name: adam
  lr: 1.0e-3
target_kl: 0.02
dual:
  rule: pid
  k_p: 0.1
  k_i: 0.01
  k_d: 0.01
  d_delay: 10
  p_ema: 0.95
  d_ema: 0.95
initial_multiplier: 0.001         # I_0
