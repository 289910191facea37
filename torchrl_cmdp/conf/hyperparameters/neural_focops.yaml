# FOCOPS (Zhang, Vuong & Ross 2020; OmniSafe's FOCOPS defaults): the constrained step solved in policy space,
# pi* ~ pi_t exp(A_L / lambda_F), then projected by minimising KL(pi_theta || pi*) on states within delta of pi_t
# (docs/algorithms.md §FOCOPS); the multiplier nu by Adam on the dual, capped at 2.
defaults:
  - neural_base
  - _self_
primal:
  loss: focops
  temperature: 1.5          # lambda_F: the greediness of pi* (OmniSafe's focops_lam)
  kl_bound: 0.02            # delta: a state farther than this from pi_t leaves the loss (focops_eta)
actor_optimizer:
  name: adam
  lr: 3.0e-4                # OmniSafe's actor lr
target_kl: 0.02             # OmniSafe's kl_early_stop: a seed stops after the epoch whose KL exceeds it
dual:
  rule: optimizer           # OmniSafe's Lagrange: Adam on nu, lambda_lr 0.035
  optimizer: adam
  lr: 0.035
initial_multiplier: 0.001
max_multiplier: 2.0         # OmniSafe's lagrangian_upper_bound
