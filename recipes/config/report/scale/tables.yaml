# The paper's selected configurations (Tables 1-3: every algorithm's defaults, {} = no grid) at full length,
# 5 seeds: its Figures 1-4 and the claims of its experiments section (docs/reference.md §6).
name: tables
seeds: [1, 2, 3, 4, 5]
final_window:    # "final" = the mean of the last logged iterations: 1 for the exact gridworld values,
  gridworld: 1   # 20 for CartPole's Monte-Carlo estimates (as in the README)
  cartpole: 20
model_based:
  gammas: [0.9, 0.8, 0.7]
  iterations: 1500
  log_every: 10
  sample_every: 100
  grids: {smdpo: {}, gda: {}, cbp: {}}
model_free:
  n_samples: [1000, 2000, 3000]
  iterations: 1500
  log_every: 10
  sample_every: 100
  grids: {smdpo: {}, gda: {}, cbp: {}}
cartpole:
  iterations: 150
  trajectories: 50
  configs:
    smdpo: [{}]
    gda: [{}]
    cbp: [{}]
