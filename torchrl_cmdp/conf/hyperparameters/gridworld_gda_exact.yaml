# GDA, model-based gridworld: the paper's Table 1 (gamma = 0.9); docs/reference.md §5.2, §6
actor_optimizer:
  lr: 0.1         # alpha_pi, the NPG step
dual:
  lr: 0.01        # alpha_lambda, projected gradient descent on lambda
