name: small
seeds: [1, 2, 3]
final_window:    # "final" = the mean of the last logged iterations (scale=tables: 20 for CartPole)
  gridworld: 1
  cartpole: 1
model_based:
  gammas: [0.9, 0.8, 0.7]
  iterations: 300
  log_every: 5
  sample_every: 50
  grids:
    smdpo: {eta: [1.0, 10.0], dual.lr: [0.01, 0.1], inner_steps: [10]}
    gda: {actor_optimizer.lr: [0.1, 1.0], dual.lr: [0.01, 0.1]}
    cbp: {dual.alpha: [5.0, 100.0]}
model_free:
  n_samples: [20, 50]
  iterations: 60
  log_every: 2
  sample_every: 10
  grids:
    smdpo: {eta: [0.1, 1.0], inner_steps: [10]}
    gda: {dual.lr: [0.01, 0.1]}
    cbp: {dual.alpha: [5.0, 100.0]}
cartpole:
  iterations: 4
  trajectories: 4
  configs:
    smdpo: [{}]
    gda: [{}]
    cbp: [{}]
