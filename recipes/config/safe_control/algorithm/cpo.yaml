# CPO: the trust-region step with linearised cost constraints and a recovery step; no multiplier.
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_cpo.yaml (docs/algorithms.md §CPO)
name: cpo
