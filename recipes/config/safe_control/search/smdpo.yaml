# @package _global_
# sMDPO's hyperparameter search (docs/neural.md §search): Optuna's TPE through Hydra's Optuna sweeper, one seed,
# 3e5 steps per trial on HalfCheetah velocity, the score of recipes/safe_control.py maximised.
#   python recipes/safe_control.py +search=smdpo -m hydra.sweep.dir=<dir>      (benchmarks/search_smdpo.py)
# Resumable: every trial's directory is named by a digest of its overrides and resume=true skips a finished one, so a sweep
# run again in the same directory (same sampler seed, same scores) proposes the same trials and trains only the
# unfinished ones.
defaults:
  - override /env: halfcheetah_velocity
  - override /algorithm: smdpo
  - override /hydra/sweeper: optuna

seeds: [1]
iterations: 37              # 37 x 8 envs x 1000 steps = 296k steps
checkpoint_every: 5
resume: true
figure: false
progress: false

hydra:
  sweeper:
    sampler:
      seed: 0
      n_startup_trials: 6   # random trials before TPE models the scores
    direction: maximize
    study_name: smdpo_halfcheetah_velocity
    n_trials: 16
    n_jobs: 1               # one trial at a time: each proposal sees every earlier score
    params:
      algorithm.primal.eta: tag(log, interval(0.1, 3.0))
      algorithm.primal.kl_estimator: choice(ratio, log_ratio)
      algorithm.primal.clip_epsilon: interval(0.1, 0.3)
      algorithm.actor_optimizer.lr: tag(log, interval(1.0e-4, 3.0e-3))
      algorithm.epochs: choice(5, 10, 20)
      algorithm.minibatch_size: choice(100, 250, 1000)
      algorithm.target_kl: choice(0.02, 0.05)
      algorithm.lagrangian.rescale: choice(true, false)
  sweep:
    subdir: trial_${digest:${hydra.job.override_dirname}}   # the overrides are in its .hydra/overrides.yaml
