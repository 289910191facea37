# @package _global_
# The reference code's model-based grid searches (docs/reference.md §6): one Hydra job per algorithm (and gamma), each running its
# whole hyperparameter grid x seeds as one batched program.
#   python recipes/gridworld.py +sweep=model_based                         # local, one job after the other
#   python recipes/gridworld.py +sweep=model_based hydra/launcher=joblib   # jobs in parallel processes
#   python recipes/gridworld.py +sweep=model_based hydra/launcher=slurm    # a Slurm cluster (submitit)
# Re-running skips finished jobs and redoes interrupted ones (complete.json in each job directory).
defaults:
  - /grids@seed_grids: gridworld_model_based  # reproduction/conf/grids, shared with the report

grid: ${seed_grids.${algorithm.name}}
log_every: 10
figure: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      algorithm: smdpo,gda,cbp
      env.gamma: 0.9,0.8,0.7
  sweep:
    dir: sweeps/gridworld/model_based
    subdir: ${hydra.job.override_dirname}
