# CBP: COCOB coin betting on the actor's weights and on lambda; no learning rate (docs/algorithms.md §CBP).
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_cbp.yaml
name: cbp
