"""Primal updates and losses of sMDPO, GDA and CBP."""

from torchrl_cmdp.objectives.cbp import KTPolicyUpdate, cbp_gradient_bound
from torchrl_cmdp.objectives.common import PolicyUpdate, total_loss
from torchrl_cmdp.objectives.critics import ConstrainedCriticLoss
from torchrl_cmdp.objectives.gda import NPGPolicyUpdate
from torchrl_cmdp.objectives.smdpo import (
    SMDPOLoss,
    SMDPOPolicyUpdate,
    TabularSMDPOUpdate,
    tabular_surrogate_samples,
)

__all__ = [
    "ConstrainedCriticLoss",
    "KTPolicyUpdate",
    "NPGPolicyUpdate",
    "PolicyUpdate",
    "SMDPOLoss",
    "SMDPOPolicyUpdate",
    "TabularSMDPOUpdate",
    "cbp_gradient_bound",
    "tabular_surrogate_samples",
    "total_loss",
]
