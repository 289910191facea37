# @package _global_
# The reference code's CartPole grid for GDA (docs/reference.md §6).
#   python recipes/cartpole.py +sweep=gda hydra/launcher=joblib
defaults:
  - override /algorithm: gda

figure: false
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      algorithm.dual.lr: 0.0001,0.001,0.01,0.1
      algorithm.actor_optimizer.lr: 0.0001,0.001,0.01,0.1
  sweep:
    dir: sweeps/cartpole/gda
    subdir: ${hydra.job.override_dirname}
