# @package _global_
# The reference code's CartPole grid for sMDPO (docs/reference.md §6): one Hydra job per point, its 5 seeds batched.
#   python recipes/cartpole.py +sweep=smdpo hydra/launcher=slurm
defaults:
  - override /algorithm: smdpo

figure: false
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      algorithm.eta: 0.1,1.0,10.0,100.0,1000.0
      algorithm.dual.lr: 0.0001,0.001,0.01,0.1,1.0
      algorithm.actor_optimizer.lr: 0.0001,0.001,0.01,0.1,1.0
      algorithm.inner_steps: 1,10,100
      trajectories: 10,20,50
  sweep:
    dir: sweeps/cartpole/smdpo
    subdir: ${hydra.job.override_dirname}
