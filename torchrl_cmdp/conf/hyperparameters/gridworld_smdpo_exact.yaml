# sMDPO, model-based gridworld: the paper's Table 1 (gamma = 0.9); docs/reference.md §5.1, §6
actor_optimizer:
  lr: 1.0                 # alpha_pi, inner gradient-ascent step
dual:
  lr: 0.01                # alpha_lambda, projected gradient descent on lambda
eta: 10.0                 # functional step size (1/eta weighs the divergence)
inner_steps: 10           # m
state_weighting: initial  # initial: rho (reference code) | occupancy: normalised d^pi (FMA-PG theory; exact only)
