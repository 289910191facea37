env:
  name: halfcheetah_velocity
  maker: velocity
  task: halfcheetah
  envs_per_seed: 8
  steps_per_env: 1000
  budgets:
  - 25.0
  v_max: null
  effort_threshold: null
  normalize_observations: true
algorithm:
  name: smdpo
  primal:
    loss: smdpo
    eta: 0.3
    kl_estimator: ratio
  lr: 0.0003
  epochs: 10
  minibatch_size: 100
  max_grad_norm: 0.5
  target_kl: 0.02
  dual:
    rule: gradient
    lr: 0.05
  lambda_init: 0.0
  max_multiplier: 100.0
  multiplier_timing: next
  lagrangian:
    standardize: true
    rescale: false
seeds:
- 1
iterations: 125
device: cpu
threads: 1
checkpoint_every: 5
resume: true
progress: false
figure: false
network:
  num_cells:
  - 64
  - 64
  activation: tanh
  distribution: normal
critic:
  lr: 0.001
gae:
  gamma: 0.99
  lmbda: 0.95
cost_window: 10
