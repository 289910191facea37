# GDA, model-free gridworld: the paper's Table 2 (n = 3000); docs/reference.md §5.2, §6
actor_optimizer:
  lr: 0.1
dual:
  lr: 0.1
