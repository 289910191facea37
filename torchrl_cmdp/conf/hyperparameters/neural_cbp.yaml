# CBP with a network: coin betting on both players, no learning rate anywhere. COCOB-Backprop (Orabona & Tommasi
# 2017) on the actor's weights for the Lagrangian policy gradient, COCOB on lambda (the paper's CBP dual).
defaults:
  - neural_base
  - _self_
primal:
  loss: policy_gradient     # -mean(r * A_L), r = pi / pi_t
actor_optimizer:
  name: cocob
  alpha: 10000.0            # COCOB-Backprop's warm-up steps: 100 (Orabona & Tommasi) moves every weight by
                            # ~t/100 in the first steps, too far for a policy (CartPole: 1e3 and 1e4 both learn)
  eps: 1.0e-8               # L_0
  faithful: false           # textbook COCOB (the reward uses the point played)
target_kl: 0.02             # a safety stop: COCOB has no step size to shrink
kl_check: minibatch                # stop before the first actor step beyond target_kl
dual:
  rule: cocob
  alpha: 50.0               # COCOB's warm-up (lambda moves by ~g/(alpha L) per iteration at first); the velocity
                            # tasks run 5 (benchmarks/bench_safe_velocity.py), which breaks CartPole (docs/algorithms.md §CBP)
  faithful: false           # textbook COCOB (w_t = lambda played)
  projected: true           # the bettor on lambda >= 0 (Cutkosky & Orabona's reduction): slack below lambda = 0 is
                            # not banked (the reference code's unprojected sum held lambda at 0 through violations)
