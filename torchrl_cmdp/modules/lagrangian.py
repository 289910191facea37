"""The Lagrangian advantage: one module mixes the reward and constraint advantages with the multipliers."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.keys import KeyedTensorDictModule
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier


class LagrangianAdvantage(KeyedTensorDictModule):
    """``A_L = A_r + Σ_k λ_k σ_k A_{c,k}`` (docs/algorithms.md §protocol), written to ``lagrangian_advantage``.

    ``σ_k`` comes from the :class:`~torchrl_cmdp.constraints.ConstraintSet` (−1 for a cost, so
    ``A_L = A_r − Σ λ_k A_{c,k}``; +1 for the paper's utility). The same mixing applies to Q-values (the tabular
    trainers rename the keys to ``q_reward``/``q_cost``).

    Shapes: ``advantage`` ``[*P, *E]`` or ``[*P, *E, 1]`` (TorchRL's), ``cost_advantage`` ``[*P, *E, K]`` and
    ``λ`` ``[*P, K]`` with ``P`` the independent problems (seeds); the output has ``advantage``'s shape.

    Args:
        constraints: the declared constraints (their senses give ``σ``).
        multiplier: read ``λ`` from this module (by reference); without one, ``λ`` is read from the
            ``multiplier`` key of the input.
        standardize: standardise ``A_r`` and centre each ``A_{c,k}`` over each problem's samples first
            (OmniSafe's defaults; off for the paper's algorithms).
        rescale: divide ``A_L`` by ``1 + Σ_k λ_k`` (OmniSafe, FSRL; off for the paper's algorithms).
        switch: CRPO's mix (docs/algorithms.md §CRPO): the multipliers are selection weights ``w ∈ {0, 1}^K``
            (at most one 1, :class:`~torchrl_cmdp.modules.CRPOSwitch`) and
            ``A = (1 − Σ_k w_k) A_r + Σ_k w_k σ_k A_{c,k}``: the reward advantage while every constraint holds,
            else the (sign-corrected) advantage of the selected constraint alone.
        standardize_costs: with ``standardize``, divide each centred ``A_{c,k}`` by its standard deviation too
            (OmniSafe's ``standardized_cost_adv``; CUP's projection, docs/algorithms.md §CUP).
        terms: ``"lagrangian"`` (default) the mix above; ``"reward"`` ``A_r`` alone (λ ignored, never rescaled);
            ``"costs"`` ``Σ_k λ_k σ_k A_{c,k}`` alone (CUP's two steps, docs/algorithms.md §CUP).
    """

    @dataclass
    class _AcceptedKeys:
        advantage: NestedKey = "advantage"
        cost_advantage: NestedKey = "cost_advantage"
        lagrange_multiplier: NestedKey = "lagrange_multiplier"
        lagrangian_advantage: NestedKey = "lagrangian_advantage"

    _output_fields = ("lagrangian_advantage",)

    def __init__(
        self,
        constraints: ConstraintSet,
        multiplier: LagrangeMultiplier | None = None,
        *,
        standardize: bool = False,
        rescale: bool = False,
        switch: bool = False,
        standardize_costs: bool = False,
        terms: str = "lagrangian",
        eps: float = 1e-8,
    ) -> None:
        super().__init__()
        if terms not in ("lagrangian", "reward", "costs"):
            raise ValueError(f"LagrangianAdvantage: terms must be 'lagrangian', 'reward' or 'costs', got {terms!r}.")
        self.terms = terms
        self.standardize_costs = bool(standardize_costs)
        self.constraints = constraints
        self.__dict__["multiplier"] = multiplier  # by reference: λ is not a parameter of whoever holds this
        self.standardize, self.rescale, self.eps = bool(standardize), bool(rescale), float(eps)
        if switch and rescale:
            raise ValueError("LagrangianAdvantage: switch (CRPO) and rescale exclude each other.")
        self.switch = bool(switch)

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = super().in_keys
        return keys if self.multiplier is None else [k for k in keys if k != self.tensor_keys.lagrange_multiplier]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        advantage, cost_advantage = tensordict.get(keys.advantage), tensordict.get(keys.cost_advantage)
        lam = self.multiplier.value if self.multiplier is not None else tensordict.get(keys.lagrange_multiplier)
        lam = lam.to(cost_advantage)
        squeeze = advantage.shape == (*cost_advantage.shape[:-1], 1)
        reward_term = advantage.squeeze(-1) if squeeze else advantage
        if reward_term.shape != cost_advantage.shape[:-1]:
            raise ValueError(
                f"advantage {tuple(advantage.shape)} and cost_advantage {tuple(cost_advantage.shape)} do not match "
                "(expected [..., K] costs beside a [...] or [..., 1] advantage)."
            )
        if self.standardize:
            n = lam.ndim - 1
            reward_term = (reward_term - _problem_mean(reward_term, n)) / (_problem_std(reward_term, n) + self.eps)
            cost_advantage = cost_advantage - _problem_mean(cost_advantage, n, columns=True)
            if self.standardize_costs:
                cost_advantage = cost_advantage / (_problem_std(cost_advantage, n, columns=True) + self.eps)
        if self.switch:  # CRPO: A_r while nothing is selected, else the selected constraint's advantage
            selected = lam.sum(-1)
            reward_term = reward_term * (
                1.0 - selected.reshape(*selected.shape, *([1] * (reward_term.ndim - selected.ndim)))
            )
        if self.terms == "reward":
            tensordict.set(keys.lagrangian_advantage, reward_term.unsqueeze(-1) if squeeze else reward_term)
            return tensordict
        if self.terms == "costs":
            reward_term = torch.zeros_like(reward_term)
        mixed = self.constraints.lagrangian(reward_term, cost_advantage, lam)
        if self.rescale:
            total = 1.0 + lam.sum(-1)
            mixed = mixed / total.reshape(*total.shape, *([1] * (mixed.ndim - total.ndim)))
        tensordict.set(keys.lagrangian_advantage, mixed.unsqueeze(-1) if squeeze else mixed)
        return tensordict


def _problem_mean(x: torch.Tensor, problem_dims: int, columns: bool = False) -> torch.Tensor:
    """The mean over each problem's samples (the dims after the first ``problem_dims``; with ``columns`` the last
    dim is kept), shaped to broadcast against ``x``. Reduced along one flat last dim: torch's reductions there give
    a problem the same bits in any batch."""
    lead = x.shape[:problem_dims]
    flat = x.movedim(-1, problem_dims).reshape(*lead, x.shape[-1], -1) if columns else x.reshape(*lead, -1)
    mean = flat.mean(-1)
    return (
        mean.reshape(*lead, *([1] * (x.ndim - problem_dims - 1)), x.shape[-1])
        if columns
        else mean.reshape(*lead, *([1] * (x.ndim - problem_dims)))
    )


def _problem_std(x: torch.Tensor, problem_dims: int, columns: bool = False) -> torch.Tensor:
    """The sample standard deviation over each problem's samples (with ``columns``, of each column of the last dim),
    as ``√(Σ (x − x̄)² / (n − 1))`` (``torch.std``'s float64 kernel gives a row different bits depending on the other
    rows of the batch), shaped to broadcast against ``x``."""
    lead = x.shape[:problem_dims]
    flat = x.movedim(-1, problem_dims).reshape(*lead, x.shape[-1], -1) if columns else x.reshape(*lead, -1)
    centred = flat - flat.mean(-1, keepdim=True)
    std = (centred.pow(2).sum(-1) / max(flat.shape[-1] - 1, 1)).sqrt()
    if columns:
        return std.reshape(*lead, *([1] * (x.ndim - problem_dims - 1)), x.shape[-1])
    return std.reshape(*lead, *([1] * (x.ndim - problem_dims)))
