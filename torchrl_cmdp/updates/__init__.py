"""Primal updates: closed-form or in-place updates of a policy (GDA's NPG step, CBP's KT betting, sMDPO's inner
loop), each reading a TensorDict with ``_AcceptedKeys``/``set_keys``, and :class:`LossEpochs`, the update that runs
a TorchRL loss over minibatch epochs; :class:`SampledPrimalUpdate` is the on-policy trainer's protocol."""

from torchrl_cmdp.updates.base import PolicyUpdate, SampledPrimalUpdate
from torchrl_cmdp.updates.epochs import LossEpochs
from torchrl_cmdp.updates.kt import KTPolicyUpdate, cbp_gradient_bound
from torchrl_cmdp.updates.npg import NPGPolicyUpdate
from torchrl_cmdp.updates.smdpo import SMDPOPolicyUpdate, TabularSMDPOUpdate

__all__ = [
    "KTPolicyUpdate",
    "LossEpochs",
    "NPGPolicyUpdate",
    "PolicyUpdate",
    "SampledPrimalUpdate",
    "SMDPOPolicyUpdate",
    "TabularSMDPOUpdate",
    "cbp_gradient_bound",
]
