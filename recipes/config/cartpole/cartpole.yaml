# CartPole with two constraints, tile-coded linear policies and LSTDQ (paper's Table 3 / Figure 3; docs/reference.md §3-§6).
# python recipes/cartpole.py algorithm=gda iterations=50 trajectories=20
defaults:
  - algorithm: smdpo
  - hyperparameters@algorithm: cartpole_${algorithm}  # the paper's Table 3 (torchrl_cmdp/conf)
  - _self_

iterations: 150           # T
trajectories: 50          # whole trajectories per seed and iteration (seed: 10, 20, 50)
max_episode_steps: 200    # the horizon H
seeds: [1, 2, 3, 4, 5]
gamma: 0.99
constraint_form: utility  # utility: the reference code's J_c >= b = [79, 80] | cost: indicator costs, J <= d = [7.6, 6.6]
ridge: 0.0                # LSTDQ ridge; 0: minimum-norm least squares (the reference code)
max_multiplier: 140.0     # lambda_max = 2U with the reference code's U = 70
tile_coding:              # docs/reference.md §4: tiles3's tilings, hashed into table_size features (a multiple of n_tilings)
  n_tilings: 8
  tiles: 4                # per dimension
  table_size: 4096
threads: 1                # torch intra-op threads (docs/conventions.md §threads; 2 is ~10% faster alone, 5x slower beside a job)
initial_multiplier: 1.0   # lambda_0 (the reference code: 1); clipped to max_multiplier with a warning
checkpoint_every: 10     # save the whole state every k iterations; a re-launch with resume=true continues it (0: never)
progress: true
logger: csv               # csv (metrics.csv only) | tensorboard | wandb | mlflow: TorchRL's loggers beside it
resume: true              # skip a complete run of this configuration; continue from checkpoint.pt after a kill
figure: true              # also write figure.png (return, CV_1, CV_2)

hydra:
  callbacks:              # in a multirun a failed job is named at the end; the others run
    sweep_summary:
      _target_: reproduction.launchers.SweepSummary
  searchpath:             # shared by every recipe: hydra/launcher=joblib|submitit_local|slurm|ray|ray_cluster
    - pkg://torchrl_cmdp.conf     # the algorithms' presets (hyperparameters/)
    - pkg://reproduction.conf     # the launchers (hydra/launcher) and the paper's grids
  job:
    config:
      override_dirname:  # sweep sub-directories are named by the overrides that change results
        exclude_keys: [progress, threads, resume, figure, checkpoint_every, hydra.launcher.n_jobs]
  run:
    dir: outputs/cartpole/${algorithm.name}/${now:%Y-%m-%d_%H-%M-%S_%f}
  sweep:
    dir: multirun/cartpole/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.job.override_dirname}  # named by its overrides, so a re-run finds its finished jobs
