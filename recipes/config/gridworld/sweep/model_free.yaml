# @package _global_
# The reference code's model-free grid searches (docs/reference.md §6) at n = 1000, 2000, 3000 samples per pair.
#   python recipes/gridworld.py +sweep=model_free hydra/launcher=slurm
defaults:
  - /grids@seed_grids: gridworld_model_free  # reproduction/conf/grids, shared with the report
  - override /estimator: td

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
