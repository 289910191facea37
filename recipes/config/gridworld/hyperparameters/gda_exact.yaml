# paper's Table 1 (model-based gridworld, gamma = 0.9)
policy_lr: 0.1    # alpha_pi
lambda_lr: 0.01   # alpha_lambda
