env:
  name: cartpole
  maker: cartpole
  _target_: null
  envs_per_seed: 16
  steps_per_env: 200
  max_episode_steps: 200
  budgets:
  - 7.6
  - 6.6
  sense: cost
  normalize_observations: false
  eval_every: 10
algorithm:
  name: cbp
  epochs: 10
  minibatch_size: 200
  max_grad_norm: 0.5
  target_kl: 0.02
  kl_check: minibatch
  initial_multiplier: 0.0
  max_multiplier: 100.0
  multiplier_timing: next
  lagrangian:
    standardize: true
    rescale: true
    switch: false
  primal:
    loss: policy_gradient
  actor_optimizer:
    name: cocob
    alpha: 10000.0
    eps: 1.0e-08
    faithful: false
  dual:
    rule: cocob
    alpha: 50.0
    faithful: false
    projected: true
seeds:
- 1
- 2
- 3
- 4
- 5
iterations: 60
device: cpu
threads: 1
checkpoint_every: 10
resume: true
progress: false
logger: csv
figure: false
network:
  num_cells:
  - 64
  - 64
  activation: tanh
  distribution: normal
  init_std: 1.0
critic:
  lr: 0.001
gae:
  gamma: 0.99
  lmbda: 0.95
collector:
  kind: single
  workers: 1
  ray_address: null
cost_window: 10
eval_every: ${env.eval_every}
eval_episodes: 10
score_tail: 5
