"""Primal steps that are not a loss to back-propagate: closed-form or in-place updates of a policy (GDA's NPG step,
CBP's KT betting, sMDPO's inner loop), each reading a TensorDict with ``_AcceptedKeys``/``set_keys``."""

from torchrl_cmdp.updates.base import PolicyUpdate
from torchrl_cmdp.updates.kt import KTPolicyUpdate, cbp_gradient_bound
from torchrl_cmdp.updates.npg import NPGPolicyUpdate
from torchrl_cmdp.updates.smdpo import SMDPOPolicyUpdate, TabularSMDPOUpdate

__all__ = [
    "KTPolicyUpdate",
    "NPGPolicyUpdate",
    "PolicyUpdate",
    "SMDPOPolicyUpdate",
    "TabularSMDPOUpdate",
    "cbp_gradient_bound",
]
