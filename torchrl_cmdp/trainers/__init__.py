"""Recipe trainers: the tabular primal-dual loop, algorithm assembly and batched sweeps."""

from torchrl_cmdp.trainers.algorithms import (
    ALGORITHMS,
    TabularAlgorithm,
    algorithm_spec,
    build_tabular_algorithm,
    dirichlet_initial_policies,
)
from torchrl_cmdp.trainers.primal_dual import TabularPrimalDualTrainer, TrainingDivergedError
from torchrl_cmdp.trainers.sweep import SweepResult, expand_grid, run_tabular_sweep

__all__ = [
    "ALGORITHMS",
    "SweepResult",
    "TabularAlgorithm",
    "TabularPrimalDualTrainer",
    "TrainingDivergedError",
    "algorithm_spec",
    "build_tabular_algorithm",
    "dirichlet_initial_policies",
    "expand_grid",
    "run_tabular_sweep",
]
