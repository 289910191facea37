# @package _global_
# The reference code's CartPole grid for CBP (docs/reference.md §6).
#   python recipes/cartpole.py +sweep=cbp hydra/launcher=joblib
defaults:
  - override /algorithm: cbp

figure: false
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      algorithm.dual.alpha: 0.1,0.5,5.0,50.0,250.0,500.0,750.0,1000.0
  sweep:
    dir: sweeps/cartpole/cbp
    subdir: ${hydra.job.override_dirname}
