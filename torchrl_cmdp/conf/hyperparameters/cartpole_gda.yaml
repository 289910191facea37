# GDA on CartPole, policy replayed from past LSTDQ weights and multipliers: the paper's Table 3; docs/reference.md §5.2
actor_optimizer:
  lr: 0.001        # alpha_pi
dual:
  lr: 0.1          # alpha_lambda
entropy: 0.005     # tau
