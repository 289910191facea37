env:
  name: ant_velocity
  maker: gym
  _target_: null
  id: Ant-v4
  cost: velocity
  envs_per_seed: 8
  steps_per_env: 1000
  budgets:
  - 25.0
  v_max: null
  effort_threshold: null
  max_episode_steps: null
  normalize_observations: true
  eval_every: 25
algorithm:
  name: gda
  epochs: 10
  minibatch_size: 100
  max_grad_norm: 0.5
  target_kl: null
  kl_check: epoch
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
    name: natural_gradient
    max_kl: 0.01
    damping: 0.1
    cg_iters: 15
    backtrack_steps: 15
    backtrack_coeff: 0.8
    fisher_subsample: 1
  dual:
    rule: gradient
    lr: 0.05
seeds:
- 1
- 2
- 3
iterations: 125
device: cpu
threads: 1
checkpoint_every: 5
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
  init_std: 0.25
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
