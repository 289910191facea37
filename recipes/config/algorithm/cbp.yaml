# CBP (coin-betting primal-dual, Jain et al. 2022), seed Table 1; SPEC §5.3
name: cbp
alpha: 100.0            # COCOB's alpha (the tables' "alpha_lambda")
faithful_cocob: true    # true: the seed never updates w_t (Reward stays 0); false: textbook COCOB
gradient_bound_gamma: 0.9  # the seed's tabular code fixes gamma = 0.9 in G_max; null uses env.gamma
