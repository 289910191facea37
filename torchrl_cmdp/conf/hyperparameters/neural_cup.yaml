# CUP (Yang et al. 2022; OmniSafe's CUP defaults): each batch in two stages — PPO's clipped step on the reward
# advantage alone, then the projection c * nu * r * A_c + KL(pi_theta || pi_mid) back towards the cost constraint
# (docs/algorithms.md §CUP); the multiplier nu by Adam on the dual.
defaults:
  - neural_base
  - _self_
primal:
  loss: ppo_clip            # the first stage: PPO on A_r (lagrangian.terms = reward)
  clip_epsilon: 0.2
  entropy_coeff: 0.0
projection:
  cost_scale: 5.95          # c = (1 - gamma * lambda_GAE) / (1 - gamma) at gamma 0.99, lambda_GAE 0.95 (OmniSafe's)
  epochs: 10                # the projection's epochs (OmniSafe: update_iters), each followed by the target_kl test
actor_optimizer:
  name: adam
  lr: 3.0e-4                # OmniSafe's actor lr; both stages step it
target_kl: 0.02             # OmniSafe's kl_early_stop, in both stages
dual:
  rule: optimizer           # OmniSafe's Lagrange: Adam on nu, lambda_lr 0.035
  optimizer: adam
  lr: 0.035
initial_multiplier: 0.001
