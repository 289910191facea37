# GDA: the natural-gradient step on the Lagrangian policy gradient, projected-gradient dual (TRPO-Lagrangian).
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_gda.yaml (docs/algorithms.md §GDA)
name: gda
