# GDA with a network: the natural-gradient (TRPO) step on the Lagrangian policy gradient, projected-gradient dual:
# the TRPO-Lagrangian family (OmniSafe's NaturalPG/TRPOLag step: 15 CG iterations, damping 0.1, delta 0.01,
# 15 line-search steps of factor 0.8). One trust-region step per batch; the epochs train the critics.
defaults:
  - neural_base
  - _self_
primal:
  loss: policy_gradient     # -mean(r * A_L), r = pi / pi_t
actor_optimizer:
  name: natural_gradient
  max_kl: 0.01              # delta: the trust region's radius in mean KL
  damping: 0.1
  cg_iters: 15
  backtrack_steps: 15
  backtrack_coeff: 0.8
  fisher_subsample: 1       # Fisher-vector products on every k-th sample (OpenAI baselines' TRPO: 5)
dual:
  rule: gradient
  lr: 0.05
