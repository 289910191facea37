"""Recipe trainers: the primal-dual loops (tabular, CartPole's linear policies, on-policy neural) and batched
sweeps; the algorithms they run are entries of :mod:`torchrl_cmdp.algorithms`."""

from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDualTrainer
from torchrl_cmdp.trainers.presets import DUAL_RULES, PRIMAL_LOSSES, make_dual_rule, make_primal_loss
from torchrl_cmdp.trainers.primal_dual import TabularPrimalDualTrainer
from torchrl_cmdp.trainers.sweep import SweepResult, expand_grid, run_tabular_sweep
from torchrl_cmdp.utils import TrainingDivergedError

__all__ = [
    "DUAL_RULES",
    "OnPolicyPrimalDualTrainer",
    "PRIMAL_LOSSES",
    "SweepResult",
    "TabularPrimalDualTrainer",
    "TrainingDivergedError",
    "expand_grid",
    "make_dual_rule",
    "make_primal_loss",
    "run_tabular_sweep",
]
