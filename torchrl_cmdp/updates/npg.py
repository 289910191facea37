"""GDA's primal step: natural policy gradient for softmax policies (Ding et al. 2020; docs/reference.md §5.2)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.objectives.linear import LinearSurrogateLoss
from torchrl_cmdp.updates.base import PolicyUpdate
from torchrl_cmdp.utils import as_hyperparameter, expand_right


class NPGPolicyUpdate(PolicyUpdate):
    """``π_{t+1}(a|s) ∝ π_t(a|s) · exp(α_π Q_L(s, a))`` — i.e. ``θ ← θ + α_π Q_L`` on softmax logits: one SGD step
    on the linear surrogate ``−Σ Q_L · θ`` (docs/algorithms.md §GDA).

    As coded in the reference code (docs/reference.md §5.2): no ``1/(1−γ)`` factor; ``Q_L`` and ``A_L`` give the same
    update per state.
    The logits are kept as normalised log-probabilities, so they stay bounded.

    Args:
        policy: the tabular policy to update in place.
        lr: ``α_π > 0``, a float or ``[*B]``.
    """

    @dataclass
    class _AcceptedKeys:
        q_value: NestedKey = "q_value"

    def __init__(self, policy: TabularSoftmaxPolicy, lr: float | torch.Tensor) -> None:
        super().__init__()
        self.policy = policy
        self.register_buffer("lr", as_hyperparameter(lr, "actor_optimizer.lr (alpha_pi)"))
        self.loss = LinearSurrogateLoss(policy.logits)
        self.optimizer = torch.optim.SGD([policy.logits], lr=1.0)  # stateless: α_π is in the slope, per problem

    def forward(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        """One SGD step of size 1 on the linear surrogate ``−Σ α_π Q_L · θ`` (``α_π`` per problem in the slope, so
        the step is ``θ ← θ + α_π Q_L``), then the logits renormalised (docs/algorithms.md §GDA)."""
        q = tensordict.get(self.tensor_keys.q_value).detach()
        slope = TensorDict(slope=expand_right(self.lr.to(q), q.ndim) * q)
        self.optimizer.zero_grad(set_to_none=True)
        with torch.enable_grad():
            self.loss(slope)["loss_objective"].backward()
        self.optimizer.step()
        logits = self.policy.logits
        logits.grad = None
        with torch.no_grad():
            logits.sub_(torch.logsumexp(logits, -1, keepdim=True))
        return {}
