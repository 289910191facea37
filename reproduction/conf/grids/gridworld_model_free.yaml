# The reference code's model-free grid searches per algorithm (docs/reference.md §6); used by
# recipes/gridworld.py +sweep=model_free and recipes/report.py scale=paper
smdpo:
  eta: [0.1, 1.0, 10.0, 100.0, 1000.0]
  dual.lr: [0.0001, 0.001, 0.01, 0.1, 1.0]
  actor_optimizer.lr: [0.001, 0.01, 0.1, 1.0]
  inner_steps: [1, 10, 100]
gda:
  actor_optimizer.lr: [0.0001, 0.001, 0.01, 0.1, 1.0]
  dual.lr: [0.0001, 0.001, 0.01, 0.1, 1.0]
cbp:
  dual.alpha: [1.0, 2.0, 5.0, 8.0, 15.0, 50.0, 100.0, 300.0, 500.0]
