"""Recipe trainers: the two primal-dual loops (exact/tabular; sampled on-policy, for linear and neural policies)
and batched sweeps; the algorithms they run are entries of :mod:`torchrl_cmdp.algorithms`."""

from torchrl_cmdp.trainers.cartpole import cartpole_trainer
from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDualTrainer
from torchrl_cmdp.trainers.primal_dual import TabularPrimalDualTrainer
from torchrl_cmdp.trainers.sweep import SweepResult, expand_grid, run_tabular_sweep
from torchrl_cmdp.utils import TrainingDivergedError

__all__ = [
    "OnPolicyPrimalDualTrainer",
    "SweepResult",
    "TabularPrimalDualTrainer",
    "TrainingDivergedError",
    "cartpole_trainer",
    "expand_grid",
    "run_tabular_sweep",
]
