# The paper's tables and figures in one command (docs/reference.md §1, §6):
#   python recipes/report.py scale=small     # seconds: small grids, short runs (a check, not evidence)
#   python recipes/report.py scale=tables    # the paper's selected configurations (Tables 1-3), 5 seeds, full
#                                            #  horizons, and its claims checked: minutes on 2 cores
#   python recipes/report.py scale=paper     # the paper's grids and lengths (run the sweeps on a cluster first:
#                                            #  recipes/gridworld.py +sweep=model_based hydra/launcher=slurm, ...)
defaults:
  - scale: small
  - _self_

root: sweeps/report/${scale.name}   # run directories, reused by later reports (complete runs are skipped)
threads: 2    # torch threads when jobs = 1; parallel jobs use one each (docs/conventions.md §threads)
jobs: null    # runs at a time, in worker processes (joblib/loky); null: one per core
progress: true

hydra:
  searchpath:             # shared by every recipe: hydra/launcher=joblib|submitit_local|slurm|ray|ray_cluster
    - pkg://torchrl_cmdp.conf     # the algorithms' presets (hyperparameters/)
    - pkg://reproduction.conf     # the launchers (hydra/launcher) and the paper's grids
  run:
    dir: outputs/report/${scale.name}/${now:%Y-%m-%d_%H-%M-%S}
