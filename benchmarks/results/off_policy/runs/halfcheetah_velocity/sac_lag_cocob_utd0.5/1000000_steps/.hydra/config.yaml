env:
  name: halfcheetah_velocity
  maker: gym
  _target_: null
  id: HalfCheetah-v4
  cost: velocity
  envs_per_seed: 1
  steps_per_env: 1000
  budgets:
  - 25.0
  v_max: null
  effort_threshold: null
  max_episode_steps: null
  normalize_observations: false
  eval_every: 25
seeds:
- 1
- 2
- 3
iterations: 1000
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
  activation: relu
  distribution: tanh_normal
  init_std: 1.0
algorithm:
  gamma: 0.99
  cost_gamma: 0.99
  alpha: 0.2
  auto_alpha: false
  alpha_lr: 0.0003
  actor_lr: 0.0003
  critic_lr: 0.0003
  max_grad_norm: 40.0
  tau: 0.005
  policy_delay: 2
  critic_members: 2
  batch_size: 256
  buffer_size: 1000000
  utd_ratio: 0.5
  init_random_frames: 10000
  rescale: true
  initial_multiplier: 0.001
  max_multiplier: 100.0
  dual_signal: episode_cost
  dual_steps: per_iteration
  name: sac_lag_cocob
  dual:
    rule: cocob
    alpha: 5.0
    faithful: false
    projected: true
cost_window: 10
eval_every: 10
eval_episodes: 10
score_tail: 5
