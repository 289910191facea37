# CBP on CartPole, KT coin betting replayed from past weights and multipliers: the paper's Table 3; docs/reference.md §5.3
dual:                  # COCOB on lambda
  alpha: 50.0          # COCOB's alpha
  faithful: true       # false: textbook COCOB
entropy: 0.005         # tau
