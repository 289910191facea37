# GDA, model-free gridworld: the paper's Table 2 (n = 3000); docs/reference.md §5.2, §6
policy_lr: 0.1
lambda_lr: 0.1
