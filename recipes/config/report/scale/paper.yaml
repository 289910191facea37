# The paper's grids (docs/reference.md §6) and run lengths; the CartPole configurations are Table 3's.
defaults:  # the grids are the sweeps' (reproduction/conf/grids)
  - /grids@model_based.grids: gridworld_model_based
  - /grids@model_free.grids: gridworld_model_free
  - _self_

name: paper
seeds: [1, 2, 3, 4, 5]
final_window:    # "final" = the mean of the last logged iterations (scale=tables: 20 for CartPole)
  gridworld: 1
  cartpole: 1
model_based:
  gammas: [0.9, 0.8, 0.7]
  iterations: 1500
  log_every: 10
  sample_every: 100
model_free:
  n_samples: [1000, 2000, 3000]
  iterations: 1500
  log_every: 10
  sample_every: 100
cartpole:
  iterations: 150
  trajectories: 50
  configs:
    smdpo: [{}]
    gda: [{}]
    cbp: [{}]
