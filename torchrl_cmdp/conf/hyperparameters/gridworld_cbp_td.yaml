# CBP, model-free gridworld: the paper's Table 2 (n = 3000); docs/reference.md §5.3, §6
dual:
  alpha: 5.0
  faithful: true
gradient_bound_gamma: 0.9
