"""CBP's primal step: per-state learning with expert advice on the KT potential (Jain et al. 2022; docs/reference.md
§5.3)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.modules.policy_steps import kt_step
from torchrl_cmdp.updates.base import PolicyUpdate
from torchrl_cmdp.utils import as_hyperparameter, expand_right


class KTPolicyUpdate(PolicyUpdate):
    """Coin-betting policy update with actions as experts (Orabona & Pál 2016, Alg. 2), as the reference code codes it.

    Per ``(s, a)``, with ``sum_g = 0``, ``wealth = 1``, ``w = 1`` and ``π₁`` the initial policy, at step
    ``t = 1, 2, …`` with ``g = Q_L / G_max``::

        g̃ = g − ⟨g(s, ·), π_t(·|s)⟩            (then max(g̃, 0) wherever w ≤ 0)
        sum_g += g̃;   wealth += g̃ · w;   w = sum_g · wealth / t
        p̂ = π₁ · max(0, w);   π_{t+1}(·|s) = p̂ / ‖p̂‖₁   (π₁(·|s) if ‖p̂‖₁ = 0)

    Args:
        policy: the tabular policy to update in place; its current distribution is ``π₁``.
        gradient_bound: ``G_max = (1 + Σ_k λ_max,k) / (1 − γ)`` (see :func:`cbp_gradient_bound`).
    """

    @dataclass
    class _AcceptedKeys:
        probs: NestedKey = "probs"
        q_value: NestedKey = "q_value"

    def __init__(self, policy: TabularSoftmaxPolicy, gradient_bound: float | torch.Tensor) -> None:
        super().__init__()
        self.policy = policy
        self.register_buffer("gradient_bound", as_hyperparameter(gradient_bound, "gradient_bound (G_max)"))
        initial = policy.probs()
        self.register_buffer("initial_probs", initial.clone())
        self.register_buffer("sum_grad", torch.zeros_like(initial))
        self.register_buffer("wealth", torch.ones_like(initial))
        self.register_buffer("bet", torch.ones_like(initial))
        self.register_buffer("step_count", torch.zeros((), dtype=torch.long))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        probs = tensordict.get(self.tensor_keys.probs)
        q = tensordict.get(self.tensor_keys.q_value)
        self.step_count += 1
        g = q / expand_right(self.gradient_bound.to(q), q.ndim)
        self.sum_grad, self.wealth, self.bet, new_probs = kt_step(
            self.sum_grad, self.wealth, self.bet, g, probs, self.step_count, self.initial_probs
        )
        self.policy.set_probs_(new_probs)
        return tensordict


def cbp_gradient_bound(max_multipliers: torch.Tensor, gamma: float, entropy: float = 0.0) -> float:
    """``G_max = (1 + Σ_k λ_max,k) / (1 − γ) + 25 τ``: a bound on ``|Q_L − τ max(log π, −25)|`` (docs/reference.md
    §5.3).

    The tabular reference code has no entropy term (``τ = 0``) and fixes ``γ = 0.9`` here; CartPole's has
    ``τ = 5e-3``, whose term is at most ``25 τ`` because ``log π`` is clipped at −25."""
    return float((1.0 + torch.as_tensor(max_multipliers, dtype=torch.float64).sum()) / (1.0 - gamma) + 25.0 * entropy)
