# GDA with a network: the natural-gradient (TRPO) step on the Lagrangian policy gradient, projected-gradient dual:
# the TRPO-Lagrangian family (OmniSafe's NaturalPG/TRPOLag step: 15 CG iterations, damping 0.1, delta 0.01,
# 15 line-search steps of factor 0.8). One trust-region step per batch; the epochs train the critics.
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
epochs: 10                  # critic epochs
minibatch_size: 200
max_grad_norm: 0.5          # the critics' clipping (the natural-gradient step is bounded by its trust region)
target_kl: null
kl_check: epoch                    # epoch: the target_kl test after each epoch | minibatch: before each step
dual:
  rule: gradient
  lr: 0.05
initial_multiplier: 0.0
max_multiplier: 100.0
multiplier_timing: next     # OmniSafe's order: lambda first
lagrangian:
  standardize: true         # standardise A_r, centre A_c per batch
  rescale: true             # OmniSafe's (A_r - lambda A_c) / (1 + lambda)
  switch: false             # CRPO's reward-or-cost switch (docs/algorithms.md §CRPO)
