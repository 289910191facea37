# GDA (NPG primal-dual, Ding et al. 2020), seed Table 1; SPEC §5.2
name: gda
policy_lr: 0.1          # alpha_pi
lambda_lr: 0.01         # alpha_lambda
