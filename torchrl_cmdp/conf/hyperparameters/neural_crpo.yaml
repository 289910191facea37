# CRPO (Xu, Liang & Lan 2021; OmniSafe's CRPO): no multiplier. Each update follows the reward advantage while every
# constraint is within its budget plus a tolerance, else the advantage of the most violated constraint alone;
# natural-gradient (TRPO) steps as OmniSafe's.
defaults:
  - neural_base
  - _self_
primal:
  loss: policy_gradient
actor_optimizer:
  name: natural_gradient
  max_kl: 0.01
  damping: 0.1
  cg_iters: 15
  backtrack_steps: 15
  backtrack_coeff: 0.8
  fisher_subsample: 1
dual:
  rule: crpo
  tolerance: 0.0            # in cost units (OmniSafe: 2.0 on a budget of 25; 0 keeps CartPole's small budgets)
max_multiplier: 1.0         # the switch's weights are 0 or 1
lagrangian:
  rescale: false
  switch: true              # A = A_r, or -A_c of the selected constraint
