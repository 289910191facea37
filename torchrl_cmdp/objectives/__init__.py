"""Losses (TorchRL ``LossModule``s): the sMDPO surrogate, the Lagrangian policy gradient (GDA, CBP) and the
critics' regression; closed-form primal steps
are in :mod:`torchrl_cmdp.updates`."""

from torchrl_cmdp.objectives.common import total_loss
from torchrl_cmdp.objectives.critics import ConstrainedCriticLoss
from torchrl_cmdp.objectives.dual import LagrangeDualLoss
from torchrl_cmdp.objectives.policy_gradient import LagrangianPGLoss
from torchrl_cmdp.objectives.smdpo import SMDPOLoss, tabular_surrogate_samples

__all__ = [
    "ConstrainedCriticLoss",
    "LagrangeDualLoss",
    "LagrangianPGLoss",
    "SMDPOLoss",
    "tabular_surrogate_samples",
    "total_loss",
]
