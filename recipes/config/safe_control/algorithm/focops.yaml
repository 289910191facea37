# FOCOPS: the constrained step in policy space, projected onto the network by KL within a per-state bound.
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_focops.yaml (docs/algorithms.md §FOCOPS)
name: focops
