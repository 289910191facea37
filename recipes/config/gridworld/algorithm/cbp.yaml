# CBP (coin-betting primal-dual, Jain et al. 2022; SPEC §5.3); alpha in hyperparameters/cbp_<estimator>.yaml
name: cbp
faithful_cocob: true       # true: the seed never updates w_t (Reward stays 0); false: textbook COCOB
gradient_bound_gamma: 0.9  # the seed's tabular code fixes gamma = 0.9 in G_max; null uses env.gamma
