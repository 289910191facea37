# paper's Table 1 (model-based gridworld, gamma = 0.9)
policy_lr: 1.0    # alpha_pi, inner gradient-ascent step
lambda_lr: 0.01   # alpha_lambda, projected gradient descent on lambda
eta: 10.0         # functional step size (1/eta weighs the divergence)
inner_steps: 10   # m
