# CPPO-PID: ClipPPOLoss with the PID Lagrangian (Stooke et al. 2020; OmniSafe CPPOPID defaults).
primal:
  loss: ppo_clip
  clip_epsilon: 0.2
  entropy_coeff: 0.0
actor_optimizer:
  name: adam
  lr: 1.0e-3
epochs: 10
minibatch_size: 200
max_grad_norm: 0.5
target_kl: 0.02
kl_check: epoch                    # epoch: the target_kl test after each epoch | minibatch: before each step
dual:
  rule: pid
  k_p: 0.1
  k_i: 0.01
  k_d: 0.01
  d_delay: 10
  p_ema: 0.95
  d_ema: 0.95
initial_multiplier: 0.001         # I_0
max_multiplier: 100.0
multiplier_timing: next
lagrangian:
  standardize: true
  rescale: true             # OmniSafe's (A_r - lambda A_c) / (1 + lambda)
  switch: false             # CRPO's reward-or-cost switch (docs/algorithms.md §CRPO)
