# The paper's tables and figures in one command (docs/reference.md §1, §6):
#   python recipes/report.py scale=small     # minutes on a laptop: small grids, short runs
#   python recipes/report.py scale=paper     # the paper's grids and lengths (run the sweeps on a cluster first:
#                                            #  recipes/gridworld.py +sweep=model_based hydra/launcher=slurm, ...)
defaults:
  - scale: small
  - _self_

root: sweeps/report/${scale.name}   # run directories, reused by later reports (complete runs are skipped)
threads: 2

hydra:
  searchpath:             # launchers shared by every recipe: hydra/launcher=joblib|submitit_local|slurm|ray|ray_cluster
    - pkg://torchrl_cmdp.conf
  run:
    dir: outputs/report/${scale.name}/${now:%Y-%m-%d_%H-%M-%S}
