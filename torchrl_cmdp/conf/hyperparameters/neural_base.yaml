# What every neural preset shares unless it says otherwise: each neural_<name>.yaml starts from this table
# (its defaults list) and names only what differs (docs/neural.md §presets).
epochs: 10                  # passes over each batch (sMDPO's m)
minibatch_size: 200         # samples per seed in a minibatch
max_grad_norm: 0.5          # each seed's gradient norm bound
target_kl: null             # a seed stops once its KL from pi_t exceeds it (null: never)
kl_check: epoch             # epoch: the target_kl test after each epoch | minibatch: before each step
initial_multiplier: 0.0
max_multiplier: 100.0
multiplier_timing: next     # next: the dual step comes first (OmniSafe) | current: lambda_t
lagrangian:
  standardize: true         # standardise A_r, centre A_c per batch
  rescale: true             # divide A_L by 1 + sum(lambda)
  switch: false             # CRPO's reward-or-cost switch (docs/algorithms.md §CRPO)
