"""Policies and Lagrange multipliers."""

from torchrl_cmdp.modules.multipliers import (
    COCOB,
    LagrangeMultiplier,
    MultiplierUpdateRule,
    ProjectedGradientDescent,
)
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy, make_tabular_actor, tabular_softmax

__all__ = [
    "COCOB",
    "LagrangeMultiplier",
    "MultiplierUpdateRule",
    "ProjectedGradientDescent",
    "TabularSoftmaxPolicy",
    "make_tabular_actor",
    "tabular_softmax",
]
