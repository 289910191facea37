# @package algorithm
# SAC-Lagrangian with OmniSafe's dual: Adam on lambda (lr 0.001), on the windowed episode cost.
name: sac_lag
dual:
  rule: optimizer
  optimizer: adam
  lr: 1.0e-3
