# Gridworld CMDP, model-based (paper's Table 1 / Figure 1) or model-free (Table 2 / Figure 2); docs/reference.md §2, §3, §5, §6.
# python recipes/gridworld.py algorithm=gda env.gamma=0.8 iterations=500 seeds=[1,2]
# python recipes/gridworld.py estimator=td n_samples=3000        # Table-2 defaults for the chosen algorithm
# A batched sweep inside one process: python recipes/gridworld.py grid='{eta:[0.1,1,10],actor_optimizer.lr:[0.1,1]}'
defaults:
  - algorithm: smdpo
  - estimator: exact
  - hyperparameters@algorithm: gridworld_${algorithm}_${estimator}  # the reference code's table for this algorithm and setting
  - _self_

env:
  gamma: 0.9              # setting gamma alone picks the reference code's paired threshold b (docs/reference.md §2)
  threshold: null         # an explicit b overrides the pairing
  extra_constraints: false  # add the reference code's two unused constraints (3 in all)
iterations: 1500
n_samples: 3000           # estimator=td: TD updates per state-action pair and iteration (seed: 1000/2000/3000)
seeds: [1, 2, 3, 4, 5]
multiplier_timing: current  # current: lambda_t (reference code) | next: lambda_{t+1} (paper's Algorithm 1)
max_multiplier: null      # null: 2U from the LP (docs/reference.md §2)
grid: null                # {hyperparameter: [values]}: the grid x seeds run as one batched program
log_every: 1              # keep every k-th iteration in metrics.csv (the last one always)
threads: 1                # torch intra-op threads (docs/conventions.md §threads; benchmarks/bench_threads.py)
workers: null             # estimator=td: threads the seeds are split among (null: one per core); same numbers
initial_multiplier: 1.0   # lambda_0 (the reference code: 1); clipped to max_multiplier with a warning
checkpoint_every: 100     # save the whole state every k iterations; a re-launch with resume=true continues it (0: never)
progress: true
logger: csv               # csv (metrics.csv only) | tensorboard | wandb | mlflow: TorchRL's loggers beside it
resume: true              # skip a complete run of this configuration; continue from checkpoint.pt after a kill
figure: true              # also write figure.png (OG, CV, running-average OG)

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
        exclude_keys: [progress, threads, workers, resume, figure, checkpoint_every, hydra.launcher.n_jobs]
  run:
    dir: outputs/gridworld/${estimator.name}/${algorithm.name}/${now:%Y-%m-%d_%H-%M-%S_%f}
  sweep:
    dir: multirun/gridworld/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.job.override_dirname}  # named by its overrides, so a re-run finds its finished jobs
