# Neural-network policies on constrained envs: one on-policy primal-dual trainer, algorithm = primal loss × dual rule.
# python recipes/safe_control.py env=cartpole algorithm=ppo_lag     (docs/neural.md)
defaults:
  - env: cartpole
  - algorithm: smdpo
  - hyperparameters@algorithm: neural_${algorithm}  # the preset's defaults (torchrl_cmdp/conf)
  - _self_

seeds: [1, 2, 3, 4, 5]      # run numbers; they train as one batch (stacked networks, a stream per seed)
iterations: 60              # collection + update rounds (60 × 16 envs × 200 steps = 192k steps per seed)
device: cpu                 # cpu | cuda: networks, losses, advantages and the replay buffer
threads: 1                  # torch intra-op threads: small per-call tensors; oversubscribed threads cost up to 20×
checkpoint_every: 10        # save the whole state (and policy.pt) every k iterations; a re-launch with resume=true continues it (0: never)
resume: true                # skip a complete run of this configuration; continue from checkpoint.pt after a kill
progress: true
logger: csv                 # csv (metrics.csv only) | tensorboard | wandb | mlflow: TorchRL's loggers beside it
figure: true
network:
  num_cells: [64, 64]
  activation: tanh
  distribution: normal      # continuous actions: normal (state-independent std, OmniSafe's) | tanh_normal
  init_std: 1.0             # the Gaussian's initial σ (OmniSafe's log σ = 0); Ant's ‖a‖² charge: docs/neural.md §envs
critic:
  lr: 1.0e-3
gae:
  gamma: 0.99
  lmbda: 0.95
collector:
  kind: single              # single: this process | multi: MultiSyncCollector processes | ray: RayCollector
  workers: 1                # processes / Ray actors; must divide env.envs_per_seed
  ray_address: null         # collector.kind=ray: an existing cluster (host:port), null: a local Ray instance
cost_window: 10             # batches of the running episode-cost window (used when no episode ended)
eval_every: ${env.eval_every}   # k > 0: evaluate the policy every k iterations and after the last (eval.csv, best_policy.pt); 0: never
eval_episodes: 10           # evaluation episodes per seed, deterministic actions, from the evaluation stream
score_tail: 5               # the score (what a search maximises) averages the last k iterations (docs/neural.md §search)

hydra:
  callbacks:              # in a multirun a failed job is named at the end; the others run
    sweep_summary:
      _target_: reproduction.launchers.SweepSummary
  searchpath:             # shared by every recipe: hydra/launcher=joblib|submitit_local|slurm|ray|ray_cluster
    - pkg://torchrl_cmdp.conf     # the algorithms' presets (hyperparameters/)
    - pkg://reproduction.conf     # the launchers (hydra/launcher) and the paper's grids
  run:
    dir: outputs/safe_control/${env.name}/${algorithm.name}/${now:%Y-%m-%d_%H-%M-%S_%f}
  sweep:
    dir: multirun/safe_control/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.job.override_dirname}
