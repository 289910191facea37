# paper's Table 2 (model-free gridworld, n = 3000)
policy_lr: 0.1
lambda_lr: 0.1
