"""The primal-dual protocol's reusable parts: the tabular loop and its batched sweeps (exact or TD estimates), and
the stages a recipe runs in order on collected batches (on-policy, for linear and neural policies; off-policy, from
a replay buffer); the algorithms they run are entries of :mod:`torchrl_cmdp.algorithms`."""

from torchrl_cmdp.trainers.collectors import make_collector
from torchrl_cmdp.trainers.off_policy import OffPolicyPrimalDual, OffPolicySchedule, q_cost_scale
from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDual
from torchrl_cmdp.trainers.primal_dual import TabularPrimalDualTrainer, iterate
from torchrl_cmdp.trainers.sweep import SweepResult, expand_grid, run_tabular_sweep
from torchrl_cmdp.utils import TrainingDivergedError

__all__ = [
    "OffPolicyPrimalDual",
    "OffPolicySchedule",
    "OnPolicyPrimalDual",
    "SweepResult",
    "TabularPrimalDualTrainer",
    "TrainingDivergedError",
    "expand_grid",
    "iterate",
    "make_collector",
    "q_cost_scale",
    "run_tabular_sweep",
]
