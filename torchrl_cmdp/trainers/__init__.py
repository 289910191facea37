"""The primal-dual protocol's reusable parts: the tabular loop and its batched sweeps (exact or TD estimates), and
the on-policy stages a recipe runs in order (collected batches, for linear and neural policies); the algorithms
they run are entries of :mod:`torchrl_cmdp.algorithms`."""

from torchrl_cmdp.trainers.collectors import make_collector
from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDual
from torchrl_cmdp.trainers.primal_dual import TabularPrimalDualTrainer
from torchrl_cmdp.trainers.sweep import SweepResult, expand_grid, run_tabular_sweep
from torchrl_cmdp.utils import TrainingDivergedError

__all__ = [
    "OnPolicyPrimalDual",
    "SweepResult",
    "TabularPrimalDualTrainer",
    "TrainingDivergedError",
    "expand_grid",
    "make_collector",
    "run_tabular_sweep",
]
