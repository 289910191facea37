# paper's Table 2 (model-free gridworld, n = 3000)
alpha: 5.0
