# paper's Table 1 (model-based gridworld, gamma = 0.9)
alpha: 100.0      # COCOB's alpha (the tables' "alpha_lambda")
