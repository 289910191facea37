# CBP on CartPole, KT coin betting replayed from past weights and multipliers: the paper's Table 3; docs/reference.md §5.3
alpha: 50.0            # COCOB's alpha
entropy: 0.005         # tau
faithful_cocob: true   # false: textbook COCOB
