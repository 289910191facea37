# CUP: a PPO step on the reward, then a projection onto the cost constraint within a KL of it, on every batch.
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_cup.yaml (docs/algorithms.md §CUP)
name: cup
