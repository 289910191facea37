"""Recipe trainers: the tabular primal-dual loop, algorithm assembly and batched sweeps."""

from torchrl_cmdp.trainers.algorithms import (
    ALGORITHMS,
    TabularAlgorithm,
    algorithm_spec,
    build_tabular_algorithm,
    dirichlet_initial_policies,
)
from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDualTrainer
from torchrl_cmdp.trainers.presets import DUAL_RULES, PRIMAL_LOSSES, make_dual_rule, make_primal_loss
from torchrl_cmdp.trainers.primal_dual import TabularPrimalDualTrainer, TrainingDivergedError
from torchrl_cmdp.trainers.sweep import SweepResult, expand_grid, run_tabular_sweep

__all__ = [
    "ALGORITHMS",
    "DUAL_RULES",
    "OnPolicyPrimalDualTrainer",
    "PRIMAL_LOSSES",
    "SweepResult",
    "TabularAlgorithm",
    "TabularPrimalDualTrainer",
    "TrainingDivergedError",
    "algorithm_spec",
    "build_tabular_algorithm",
    "dirichlet_initial_policies",
    "expand_grid",
    "make_dual_rule",
    "make_primal_loss",
    "run_tabular_sweep",
]
