# PPO-Lagrangian: TorchRL's ClipPPOLoss on the Lagrangian advantage; projected-gradient dual.
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_ppo_lag.yaml (docs/neural.md §presets)
name: ppo_lag
