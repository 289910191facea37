# Off-policy constrained RL: SAC-Lagrangian on a replay buffer, seeds batched (docs/off_policy.md).
# python recipes/off_policy.py env=halfcheetah_velocity            (sac=sac_lag_cocob | sac_lag_pid: another dual rule; sac_lag_auto_alpha)
defaults:
  - env: halfcheetah_velocity
  - _self_                      # this file's settings over the env's (one env per seed), under the variant's
  - sac: sac_lag                # the dual rule, its settings and the run's name (recipes/config/safe_control/sac/)

seeds: [1, 2, 3]
iterations: 1000            # 1000 × 1 env × 1000 steps = 1e6 steps per seed
device: cpu
threads: 1
checkpoint_every: 50        # iterations between checkpoints (the replay buffer is in them: docs/off_policy.md §resume)
resume: true
progress: true
logger: csv
figure: true
env:
  envs_per_seed: 1          # one env per seed (OmniSafe's vector_env_nums 1)
  normalize_observations: false   # stored observations would change meaning as the statistics move (OmniSafe: off)
network:                    # the actor's; the critics take the same sizes
  num_cells: [256, 256]
  activation: relu
  distribution: tanh_normal # a SAC policy: tanh-squashed Gaussian with a state-dependent scale
  init_std: 1.0
algorithm:                  # OmniSafe's SACLag (configs/off-policy/SACLag.yaml) unless said
  gamma: 0.99
  cost_gamma: 0.99
  alpha: 0.2                # the entropy temperature (fixed: auto_alpha false, OmniSafe's)
  auto_alpha: false
  alpha_lr: 3.0e-4
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  max_grad_norm: 40.0
  tau: 0.005                # SoftUpdate: theta' <- (1 - tau) theta' + tau theta
  policy_delay: 2           # critic steps per actor step
  critic_members: 2         # twin critics of the reward and of the costs
  batch_size: 256           # transitions per seed and gradient step
  buffer_size: 1000000      # time steps held per seed
  utd_ratio: 1.0            # gradient steps per collected step (per seed); 0.25: about a third of the time (docs/off_policy.md §compute)
  init_random_frames: 10000 # steps per seed with uniform actions and no updates (OmniSafe: start_learning_steps)
  rescale: true             # actor loss / (1 + sum(lambda))
  initial_multiplier: 0.001
  max_multiplier: 100.0
  dual_signal: episode_cost # episode_cost: the windowed episode cost (OmniSafe's) | q_cost: mean Q_c(s, pi(s)) in episode units
  dual_steps: per_update    # per_update: one dual step per gradient step on the same estimate (OmniSafe's) | per_iteration
cost_window: 10
eval_every: 10              # deterministic evaluation episodes (the off-policy convention: OmniSafe's tables)
eval_episodes: 10
score_tail: 5

hydra:
  callbacks:
    sweep_summary:
      _target_: reproduction.launchers.SweepSummary
  searchpath:
    - pkg://torchrl_cmdp.conf
    - pkg://reproduction.conf
  run:
    dir: outputs/off_policy/${env.name}/${algorithm.name}/${now:%Y-%m-%d_%H-%M-%S_%f}
  sweep:
    dir: multirun/off_policy/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.job.override_dirname}
