# sMDPO primal with CBP's parameter-free dual (COCOB coin betting; no dual step size).
defaults:
  - neural_base
  - _self_
primal:
  loss: smdpo
  eta: 0.3                  # functional step size; 1/eta weighs the KL term (large eta collapses policies)
  kl_estimator: ratio       # ratio: (r - 1) - log r (SPMA) | log_ratio: the paper's (A + 1/eta) log r
  clip_epsilon: 0.2         # PPO's pessimistic bound on r in [1 - eps, 1 + eps] (docs/algorithms.md §sMDPO) | null: unbounded
actor_optimizer:
  name: adam
  lr: 1.0e-3
dual:
  rule: cocob
  alpha: 50.0
  faithful: false          # textbook COCOB (w_t = lambda played)
lagrangian:
  rescale: false            # divide A_L by 1 + sum(lambda)
