"""Losses (TorchRL ``LossModule`` subclasses): the sMDPO surrogate, the Lagrangian policy gradient (GDA, CBP),
FOCOPS's and CUP's projection losses, the linear surrogate of the tabular NPG and KT steps, TorchRL's clipped PPO
loss with per-sample diagnostics, the soft actor-critic loss of a constrained problem (SAC-Lagrangian), the dual
loss and the critics' regression; the loops around a loss and its optimiser are in :mod:`torchrl_cmdp.updates`."""

from torchrl_cmdp.objectives.common import total_loss
from torchrl_cmdp.objectives.critics import ConstrainedCriticLoss
from torchrl_cmdp.objectives.cup import CUPProjectionLoss
from torchrl_cmdp.objectives.dual import LagrangeDualLoss
from torchrl_cmdp.objectives.focops import FOCOPSLoss
from torchrl_cmdp.objectives.linear import LinearSurrogateLoss
from torchrl_cmdp.objectives.policy_gradient import LagrangianPGLoss
from torchrl_cmdp.objectives.ppo import PerSampleClipPPOLoss
from torchrl_cmdp.objectives.sac_lagrangian import SACLagrangianLoss
from torchrl_cmdp.objectives.smdpo import SMDPOLoss, tabular_surrogate_samples

__all__ = [
    "ConstrainedCriticLoss",
    "CUPProjectionLoss",
    "FOCOPSLoss",
    "LagrangeDualLoss",
    "LagrangianPGLoss",
    "LinearSurrogateLoss",
    "PerSampleClipPPOLoss",
    "SACLagrangianLoss",
    "SMDPOLoss",
    "tabular_surrogate_samples",
    "total_loss",
]
