# sMDPO primal with CBP's parameter-free dual (COCOB coin betting; no dual step size).
name: smdpo_cocob
primal:
  loss: smdpo
  eta: 1.0                  # functional step size; 1/eta weighs the KL(pi_t || pi) term
  kl_estimator: log_ratio   # log_ratio (the paper) | ratio ((r - 1) - log r, SPMA)
lr: 3.0e-4
epochs: 10
minibatch_size: 400
max_grad_norm: 0.5
target_kl: null
dual:
  rule: cocob
  alpha: 50.0
  faithful: false          # textbook COCOB (w_t = lambda played)
lambda_init: 0.0
max_multiplier: 100.0
multiplier_timing: next     # next: the dual step comes first (OmniSafe) | current: lambda_t
lagrangian:
  standardize: true         # standardise A_r, centre A_c per batch
  rescale: false            # divide A_L by 1 + sum(lambda)
