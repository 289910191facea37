# paper's Table 2 (model-free gridworld, n = 3000)
policy_lr: 1.0
lambda_lr: 0.1
eta: 0.1
inner_steps: 100
