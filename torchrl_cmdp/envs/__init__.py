"""Constrained environments: batched TorchRL ``EnvBase``s with a ``cost`` entry beside the reward."""

from torchrl_cmdp.envs.cartpole import CartPoleCMDP, CartPoleEnv
from torchrl_cmdp.envs.gridworld import GridWorldCMDP, gridworld_model, paired_threshold
from torchrl_cmdp.envs.gym import make_gym_cmdp
from torchrl_cmdp.envs.safe import VELOCITY_TASKS, constraints_of, make_cartpole, make_gym, make_velocity_task
from torchrl_cmdp.envs.tabular import TabularCMDP, TabularCMDPEnv, TabularMDPEnv

__all__ = [
    "CartPoleCMDP",
    "CartPoleEnv",
    "GridWorldCMDP",
    "TabularCMDP",
    "TabularCMDPEnv",
    "TabularMDPEnv",
    "VELOCITY_TASKS",
    "constraints_of",
    "gridworld_model",
    "make_cartpole",
    "make_gym",
    "make_gym_cmdp",
    "make_velocity_task",
    "paired_threshold",
]
