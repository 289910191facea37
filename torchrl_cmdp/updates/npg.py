"""GDA's primal step: natural policy gradient for softmax policies (Ding et al. 2020; docs/reference.md §5.2)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.modules.policy_steps import npg_step
from torchrl_cmdp.updates.base import PolicyUpdate
from torchrl_cmdp.utils import as_hyperparameter


class NPGPolicyUpdate(PolicyUpdate):
    """``π_{t+1}(a|s) ∝ π_t(a|s) · exp(α_π Q_L(s, a))`` — i.e. ``θ ← θ + α_π Q_L`` on softmax logits.

    As coded in the reference code (docs/reference.md §5.2): no ``1/(1−γ)`` factor; ``Q_L`` and ``A_L`` give the same
    update per state.
    The logits are kept as normalised log-probabilities (:func:`npg_step` with ``τ = 0``), so they stay bounded.

    Args:
        policy: the tabular policy to update in place.
        policy_lr: ``α_π > 0``, a float or ``[*B]``.
    """

    @dataclass
    class _AcceptedKeys:
        q_value: NestedKey = "q_value"

    def __init__(self, policy: TabularSoftmaxPolicy, policy_lr: float | torch.Tensor) -> None:
        super().__init__()
        self.policy = policy
        self.register_buffer("policy_lr", as_hyperparameter(policy_lr, "policy_lr (alpha_pi)"))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        q = tensordict.get(self.tensor_keys.q_value)
        self.policy.logits.copy_(npg_step(self.policy.logits, q, self.policy_lr))
        return tensordict
