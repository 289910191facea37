# sMDPO, model-free gridworld: the paper's Table 2 (n = 3000); docs/reference.md §5.1, §6
actor_optimizer:
  lr: 1.0
dual:
  lr: 0.1
eta: 0.1
inner_steps: 100
state_weighting: initial
