"""Policies and Lagrange multipliers."""

from torchrl_cmdp.modules.linear import LinearSoftmaxPolicy, ReplayedPolicy, gather_features, make_linear_actor
from torchrl_cmdp.modules.multipliers import (
    COCOB,
    LagrangeMultiplier,
    MultiplierUpdateRule,
    ProjectedGradientDescent,
)
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy, make_tabular_actor, tabular_softmax
from torchrl_cmdp.modules.policy_steps import kt_step, npg_step

__all__ = [
    "COCOB",
    "LagrangeMultiplier",
    "LinearSoftmaxPolicy",
    "MultiplierUpdateRule",
    "ProjectedGradientDescent",
    "ReplayedPolicy",
    "TabularSoftmaxPolicy",
    "gather_features",
    "make_linear_actor",
    "kt_step",
    "make_tabular_actor",
    "npg_step",
    "tabular_softmax",
]
