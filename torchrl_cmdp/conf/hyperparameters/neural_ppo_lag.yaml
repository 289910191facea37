# PPO-Lagrangian: TorchRL's ClipPPOLoss on the Lagrangian advantage; projected-gradient dual.
defaults:
  - neural_base
  - _self_
primal:
  loss: ppo_clip
  clip_epsilon: 0.2
  entropy_coeff: 0.0
actor_optimizer:
  name: adam
  lr: 1.0e-3
target_kl: 0.02
dual:
  rule: gradient
  lr: 0.05
