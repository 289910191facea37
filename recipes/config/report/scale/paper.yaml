# The paper's grids (docs/reference.md §6) and run lengths; the CartPole configurations are Table 3's.
name: paper
seeds: [1, 2, 3, 4, 5]
model_based:
  gammas: [0.9, 0.8, 0.7]
  iterations: 1500
  log_every: 10
  sample_every: 100
  grids:
    smdpo: {eta: [0.1, 1.0, 10.0], lambda_lr: [0.0001, 0.001, 0.01, 0.1, 1.0], policy_lr: [0.001, 0.01, 0.1, 1.0], inner_steps: [1, 10, 100]}
    gda: {policy_lr: [0.0001, 0.001, 0.01, 0.1, 1.0], lambda_lr: [0.0001, 0.001, 0.01, 0.1, 1.0]}
    cbp: {alpha: [1.0, 2.0, 5.0, 8.0, 15.0, 50.0, 100.0, 300.0, 500.0]}
model_free:
  n_samples: [1000, 2000, 3000]
  iterations: 1500
  log_every: 10
  sample_every: 100
  grids:
    smdpo: {eta: [0.1, 1.0, 10.0, 100.0, 1000.0], lambda_lr: [0.0001, 0.001, 0.01, 0.1, 1.0], policy_lr: [0.001, 0.01, 0.1, 1.0], inner_steps: [1, 10, 100]}
    gda: {policy_lr: [0.0001, 0.001, 0.01, 0.1, 1.0], lambda_lr: [0.0001, 0.001, 0.01, 0.1, 1.0]}
    cbp: {alpha: [1.0, 2.0, 5.0, 8.0, 15.0, 50.0, 100.0, 300.0, 500.0]}
cartpole:
  iterations: 150
  trajectories: 50
  configs:
    smdpo: [{}]
    gda: [{}]
    cbp: [{}]
