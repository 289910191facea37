"""sMDPO's primal steps: ``m`` ascent steps on the surrogate, by autograd or in closed form (docs/reference.md
§5.1)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy, tabular_softmax
from torchrl_cmdp.objectives.smdpo import SMDPOLoss
from torchrl_cmdp.updates.base import PolicyUpdate
from torchrl_cmdp.utils import as_hyperparameter, check_count, expand_right


class SMDPOPolicyUpdate(PolicyUpdate):
    """sMDPO's primal step by autograd: ``ω₀ = θ_t``, then ``m`` steps ``ω ← ω + α_π ∇ℓ_t(ω)``; ``θ_{t+1} = ω_m``.

    Works for any actor :class:`SMDPOLoss` accepts (one batch of samples reused ``m`` times, off-policy,
    docs/reference.md §5.1). ``α_π`` may differ per problem: the actor's parameters must then lead with the batch ``B``.

    Args:
        loss: the surrogate.
        lr: ``α_π > 0`` (float or ``[*B]``).
        inner_steps: ``m ≥ 1``.

    Its input keys are those of ``loss``.
    """

    @dataclass
    class _AcceptedKeys:
        pass

    def __init__(self, loss: SMDPOLoss, lr: float | torch.Tensor, inner_steps: int) -> None:
        super().__init__()
        self.loss = loss
        self.register_buffer("lr", as_hyperparameter(lr, "actor_optimizer.lr (alpha_pi)"))
        self.inner_steps = _check_inner_steps(inner_steps)

    def forward(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        params = self.loss.actor_parameters()
        for _ in range(self.inner_steps):
            loss = self.loss(tensordict)["loss_objective"]
            grads = torch.autograd.grad(loss, params)
            with torch.no_grad():
                for p, g in zip(params, grads, strict=True):
                    p.sub_(expand_right(self.lr.to(p), p.ndim) * g)
        return {}


class TabularSMDPOUpdate(PolicyUpdate):
    """sMDPO's primal step for a tabular softmax policy, with the surrogate's gradient in closed form.

    ``∇ℓ_t(ω)[s, a] = w(s) · [π_t(a|s) A_L(s, a) − (1/η)(π_ω(a|s) − π_t(a|s))]``  (docs/reference.md §5.1)

    — exactly what autograd gives for :class:`SMDPOLoss` on :func:`tabular_surrogate_samples` (since
    ``Σ_a π_t A_L = 0``), at a fraction of the cost; the reference code's code uses this form. Where
    ``1 + η A_L > 0`` for every action, ``m → ∞`` converges to ``π_{t+1} = π_t · (1 + η A_L)``, the closed form
    ``π_t · max(1 + η A_L, 0)`` of docs/reference.md §5.1. Where ``1 + η A_L(s, a) < 0`` the weight of ``log
    π_ω(a|s)`` is
    negative, the surrogate is unbounded and the inner loop drives ``π_ω(a|s)`` to 0 instead.

    Args:
        policy: the tabular policy (logits ``θ[*B, S, A]``), updated in place.
        eta: ``η > 0`` (float or ``[*B]``).
        lr: ``α_π > 0`` (float or ``[*B]``).
        inner_steps: ``m ≥ 1``.
    """

    @dataclass
    class _AcceptedKeys:
        probs: NestedKey = "probs"
        advantage: NestedKey = "advantage"
        state_weight: NestedKey = "state_weight"

    def __init__(
        self,
        policy: TabularSoftmaxPolicy,
        eta: float | torch.Tensor,
        lr: float | torch.Tensor,
        inner_steps: int,
    ) -> None:
        super().__init__()
        self.policy = policy
        self.register_buffer("eta", as_hyperparameter(eta, "eta"))
        self.register_buffer("lr", as_hyperparameter(lr, "actor_optimizer.lr (alpha_pi)"))
        self.inner_steps = _check_inner_steps(inner_steps)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        probs = tensordict.get(self.tensor_keys.probs)
        advantage = tensordict.get(self.tensor_keys.advantage)
        weight = tensordict.get(self.tensor_keys.state_weight).unsqueeze(-1)
        lr = expand_right(self.lr.to(probs), probs.ndim)
        inv_eta = 1.0 / expand_right(self.eta.to(probs), probs.ndim)
        # ω ← ω + α w [π_t (A + 1/η) − π_ω/η]: the first term is fixed during the inner loop.
        constant = lr * weight * probs * (advantage + inv_eta)
        scale = lr * weight * inv_eta
        omega = self.policy.logits
        for _ in range(self.inner_steps):
            omega.add_(constant - scale * tabular_softmax(omega))
        self.policy.recenter_()
        return {}


def _check_inner_steps(inner_steps: int) -> int:
    return check_count(inner_steps, "inner_steps (m)")
