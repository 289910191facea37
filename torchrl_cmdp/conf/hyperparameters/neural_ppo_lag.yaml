# PPO-Lagrangian: TorchRL's ClipPPOLoss on the Lagrangian advantage; projected-gradient dual.
primal:
  loss: ppo_clip
  clip_epsilon: 0.2
  entropy_coeff: 0.0
actor_optimizer:
  name: adam
  lr: 1.0e-3
epochs: 10
minibatch_size: 200
max_grad_norm: 0.5
target_kl: 0.02
kl_check: epoch                    # epoch: the target_kl test after each epoch | minibatch: before each step
dual:
  rule: gradient
  lr: 0.05
initial_multiplier: 0.0
max_multiplier: 100.0
multiplier_timing: next
lagrangian:
  standardize: true
  rescale: true             # OmniSafe's (A_r - lambda A_c) / (1 + lambda)
  switch: false             # CRPO's reward-or-cost switch (docs/algorithms.md §CRPO)
