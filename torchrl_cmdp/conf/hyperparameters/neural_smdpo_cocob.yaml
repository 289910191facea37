# sMDPO primal with CBP's parameter-free dual (COCOB coin betting; no dual step size).
primal:
  loss: smdpo
  eta: 0.3                  # functional step size; 1/eta weighs the KL term (large eta collapses policies)
  kl_estimator: ratio       # ratio: (r - 1) - log r (SPMA) | log_ratio: the paper's (A + 1/eta) log r
  clip_epsilon: 0.2         # PPO's pessimistic bound on r in [1 - eps, 1 + eps] (docs/algorithms.md §sMDPO) | null: unbounded
actor_optimizer:
  name: adam
  lr: 1.0e-3
epochs: 10
minibatch_size: 200
max_grad_norm: 0.5
target_kl: null
kl_check: epoch                    # epoch: the target_kl test after each epoch | minibatch: before each step
dual:
  rule: cocob
  alpha: 50.0
  faithful: false          # textbook COCOB (w_t = lambda played)
initial_multiplier: 0.0
max_multiplier: 100.0
multiplier_timing: next     # next: the dual step comes first (OmniSafe) | current: lambda_t
lagrangian:
  standardize: true         # standardise A_r, centre A_c per batch
  rescale: false            # divide A_L by 1 + sum(lambda)
  switch: false             # CRPO's reward-or-cost switch (docs/algorithms.md §CRPO)
