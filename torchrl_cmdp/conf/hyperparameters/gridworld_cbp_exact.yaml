# CBP, model-based gridworld: the paper's Table 1 (gamma = 0.9); docs/reference.md §5.3, §6
dual:                      # COCOB on lambda
  alpha: 100.0             # COCOB's alpha (the tables' "alpha_lambda")
  faithful: true           # true: the reference code never updates w_t (Reward stays 0); false: textbook COCOB
gradient_bound_gamma: 0.9  # the tabular reference code fixes gamma = 0.9 in G_max; null uses env.gamma
