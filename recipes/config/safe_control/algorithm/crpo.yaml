# CRPO: reward steps while the constraints hold, cost steps on the most violated one otherwise; no multiplier.
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_crpo.yaml (docs/algorithms.md §CRPO)
name: crpo
