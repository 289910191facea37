# CBP with a network: coin betting on both players, no learning rate anywhere. COCOB-Backprop (Orabona & Tommasi
# 2017) on the actor's weights for the Lagrangian policy gradient, COCOB on lambda (the paper's CBP dual).
primal:
  loss: policy_gradient     # -mean(r * A_L), r = pi / pi_t
actor_optimizer:
  name: cocob
  alpha: 100.0              # COCOB-Backprop's warm-up constant (Orabona & Tommasi)
  eps: 1.0e-8               # L_0
  faithful: false           # textbook COCOB (the reward uses the point played)
epochs: 10
minibatch_size: 200
max_grad_norm: 0.5
target_kl: 0.02             # stop the epochs once an epoch's mean KL exceeds it (COCOB has no step size to shrink)
dual:
  rule: cocob
  alpha: 50.0
  faithful: false           # textbook COCOB (w_t = lambda played)
lambda_init: 0.0
max_multiplier: 100.0
multiplier_timing: next
lagrangian:
  standardize: true
  rescale: true
