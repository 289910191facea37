"""CBP's primal step: per-state learning with expert advice on the KT potential (Jain et al. 2022; docs/reference.md
§5.3)."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn

from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy, kt_policy
from torchrl_cmdp.objectives.linear import LinearSurrogateLoss
from torchrl_cmdp.optim.coin_betting import KT
from torchrl_cmdp.updates.base import PolicyUpdate
from torchrl_cmdp.utils import as_hyperparameter, expand_right


class KTPolicyUpdate(PolicyUpdate):
    """Coin-betting policy update with actions as experts (Orabona & Pál 2016, Alg. 2), as the reference code codes it:
    the linear loss ``−Σ_{s,a} g̃(s, a) · w(s, a)`` stepped by the :class:`~torchrl_cmdp.optim.KT` optimiser on the
    bets ``w`` (docs/algorithms.md §CBP).

    Per ``(s, a)``, with ``sum_g = 0``, ``wealth = 1``, ``w = 1`` and ``π₁`` the initial policy, at step
    ``t = 1, 2, …`` with ``g = Q_L / G_max``::

        g̃ = g − ⟨g(s, ·), π_t(·|s)⟩            (then max(g̃, 0) wherever w ≤ 0: KT's faithful form)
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
        self.bet = nn.Parameter(torch.ones_like(initial))
        self.loss = LinearSurrogateLoss(self.bet)
        self.optimizer = KT([self.bet], initial_wealth=1.0, faithful=True)

    @property
    def sum_grad(self) -> torch.Tensor:
        """``Σ g̃`` per ``(s, a)`` (the optimiser's state; zeros before the first step)."""
        return self.optimizer.state[self.bet].get("sum_outcomes", torch.zeros_like(self.bet))

    @property
    def wealth(self) -> torch.Tensor:
        return self.optimizer.state[self.bet].get("wealth", torch.ones_like(self.bet))

    def forward(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        probs = tensordict.get(self.tensor_keys.probs)
        q = tensordict.get(self.tensor_keys.q_value)
        g = q / expand_right(self.gradient_bound.to(q), q.ndim)
        outcome = TensorDict(slope=(g - (g * probs).sum(-1, keepdim=True)).detach())  # the centred coin outcomes g̃
        self.optimizer.zero_grad(set_to_none=True)
        with torch.enable_grad():
            self.loss(outcome)["loss_objective"].backward()  # ∂/∂w = −g̃
        self.optimizer.step()
        with torch.no_grad():
            self.policy.set_probs_(kt_policy(self.initial_probs, self.bet))
        return {}

    def get_extra_state(self) -> dict:
        return {"optimizer": copy.deepcopy(self.optimizer.state_dict())}

    def set_extra_state(self, state: dict) -> None:
        self.optimizer = KT([self.bet], initial_wealth=1.0, faithful=True)
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))


def cbp_gradient_bound(max_multipliers: torch.Tensor, gamma: float, entropy: float = 0.0) -> float:
    """``G_max = (1 + Σ_k λ_max,k) / (1 − γ) + 25 τ``: a bound on ``|Q_L − τ max(log π, −25)|`` (docs/reference.md
    §5.3).

    The tabular reference code has no entropy term (``τ = 0``) and fixes ``γ = 0.9`` here; CartPole's has
    ``τ = 5e-3``, whose term is at most ``25 τ`` because ``log π`` is clipped at −25."""
    return float((1.0 + torch.as_tensor(max_multipliers, dtype=torch.float64).sum()) / (1.0 - gamma) + 25.0 * entropy)
