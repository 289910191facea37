"""The primal steps: a loss and its optimiser with the loop around them (:class:`PrimalStep`, one TensorDict in,
diagnostics out) — GDA's NPG step (SGD on the linear surrogate), CBP's KT step (the KT optimiser on the bets),
sMDPO's inner steps (closed form on a table, autograd on samples) and :class:`LossEpochs`, epochs of a TorchRL loss
over minibatches; :class:`ReplayUpdate`, an off-policy method's gradient steps on a replay buffer."""

from torchrl_cmdp.updates.base import PolicyUpdate, PrimalStep, SampledStepKeys
from torchrl_cmdp.updates.epochs import EpochsState, LossEpochs, NoCritics, StagedUpdate
from torchrl_cmdp.updates.kl_stop import KLStop
from torchrl_cmdp.updates.kt import KTPolicyUpdate, cbp_gradient_bound
from torchrl_cmdp.updates.minibatches import PerSeedMinibatches
from torchrl_cmdp.updates.npg import NPGPolicyUpdate
from torchrl_cmdp.updates.off_policy import ReplayUpdate, updates_per_batch
from torchrl_cmdp.updates.seeds import NetworkSnapshot, SeedMasks
from torchrl_cmdp.updates.smdpo import SMDPOPolicyUpdate, TabularSMDPOUpdate
from torchrl_cmdp.updates.trust_region import TrustRegionStep

__all__ = [
    "EpochsState",
    "KLStop",
    "KTPolicyUpdate",
    "LossEpochs",
    "NetworkSnapshot",
    "NoCritics",
    "PerSeedMinibatches",
    "NPGPolicyUpdate",
    "PolicyUpdate",
    "PrimalStep",
    "ReplayUpdate",
    "SampledStepKeys",
    "SeedMasks",
    "SMDPOPolicyUpdate",
    "StagedUpdate",
    "TabularSMDPOUpdate",
    "TrustRegionStep",
    "cbp_gradient_bound",
    "updates_per_batch",
]
