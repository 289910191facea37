# GDA, policy replayed from past LSTDQ weights and multipliers, seed Table 3; SPEC §5.2
name: gda
policy_lr: 0.001   # alpha_pi
lambda_lr: 0.1     # alpha_lambda
entropy: 0.005     # tau
