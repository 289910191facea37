# CBP (coin-betting primal-dual, Jain et al. 2022; docs/reference.md §5.3); alpha in hyperparameters/cbp_<estimator>.yaml
name: cbp
faithful_cocob: true       # true: the reference code never updates w_t (Reward stays 0); false: textbook COCOB
gradient_bound_gamma: 0.9  # the reference code's tabular code fixes gamma = 0.9 in G_max; null uses env.gamma
