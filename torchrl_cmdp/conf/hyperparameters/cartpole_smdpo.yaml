# sMDPO with a linear softmax policy on CartPole: the paper's Table 3; docs/reference.md §5.1, §6
actor_optimizer:
  lr: 1.0          # alpha_pi
dual:
  lr: 10.0         # alpha_lambda
inner_steps: 10    # m: gradient steps reusing one batch
eta: 1.0
init_std: 1.0      # theta_0 ~ N(0, init_std^2): 1 is the reference code's; 0 starts from the uniform policy
