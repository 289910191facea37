# @package _global_
# The reference code's model-free grid searches (docs/reference.md §6) at n = 1000, 2000, 3000 samples per pair.
#   python recipes/gridworld.py +sweep=model_free hydra/launcher=slurm
defaults:
  - override /estimator: td

seed_grids:
  smdpo:
    eta: [0.1, 1.0, 10.0, 100.0, 1000.0]
    lambda_lr: [0.0001, 0.001, 0.01, 0.1, 1.0]
    policy_lr: [0.001, 0.01, 0.1, 1.0]
    inner_steps: [1, 10, 100]
  gda:
    policy_lr: [0.0001, 0.001, 0.01, 0.1, 1.0]
    lambda_lr: [0.0001, 0.001, 0.01, 0.1, 1.0]
  cbp:
    alpha: [1.0, 2.0, 5.0, 8.0, 15.0, 50.0, 100.0, 300.0, 500.0]
grid: ${seed_grids.${algorithm.name}}
log_every: 10
figure: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      algorithm: smdpo,gda,cbp
      n_samples: 1000,2000,3000
  sweep:
    dir: sweeps/gridworld/model_free
    subdir: ${hydra.job.override_dirname}
