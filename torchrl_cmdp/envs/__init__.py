"""Constrained environments: batched TorchRL ``EnvBase``s with a ``cost`` entry beside the reward."""

from torchrl_cmdp.envs.cartpole import CartPoleCMDP, CartPoleEnv
from torchrl_cmdp.envs.gridworld import GridWorldCMDP, gridworld_model, paired_threshold
from torchrl_cmdp.envs.tabular import TabularCMDP, TabularCMDPEnv, TabularMDPEnv

__all__ = [
    "CartPoleCMDP",
    "CartPoleEnv",
    "GridWorldCMDP",
    "TabularCMDP",
    "TabularCMDPEnv",
    "TabularMDPEnv",
    "gridworld_model",
    "paired_threshold",
]
