"""Policies and Lagrange multipliers."""

from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.modules.linear import (
    LinearSoftmaxPolicy,
    ReplayedPolicy,
    gather_features,
    make_linear_actor,
    npg_step,
)
from torchrl_cmdp.modules.multipliers import (
    COCOB,
    CRPOSwitch,
    FixedMultiplier,
    LagrangeMultiplier,
    MultiplierUpdateRule,
    OptimizerRule,
    PIDLagrangian,
    ProjectedGradientDescent,
)
from torchrl_cmdp.modules.networks import ProblemLinear, StateIndependentScale, make_actor, make_critic, make_mlp
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy, kt_policy, make_tabular_actor, tabular_softmax
from torchrl_cmdp.modules.tensor_output import TensorOutputModule

__all__ = [
    "COCOB",
    "LagrangeMultiplier",
    "LagrangianAdvantage",
    "LinearSoftmaxPolicy",
    "MultiplierUpdateRule",
    "CRPOSwitch",
    "FixedMultiplier",
    "OptimizerRule",
    "PIDLagrangian",
    "ProblemLinear",
    "ProjectedGradientDescent",
    "ReplayedPolicy",
    "StateIndependentScale",
    "TabularSoftmaxPolicy",
    "TensorOutputModule",
    "gather_features",
    "kt_policy",
    "make_actor",
    "make_critic",
    "make_linear_actor",
    "make_mlp",
    "make_tabular_actor",
    "npg_step",
    "tabular_softmax",
]
