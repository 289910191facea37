"""Coin-betting optimisers: no learning rate (Orabona & Pál 2016; Orabona & Tommasi 2017; docs/algorithms.md §CBP).

Each coordinate of each parameter is a coin: its outcome at step ``t`` is the negative gradient ``g̃ = −∂ℓ/∂x``,
and the optimiser bets a fraction of its wealth on it. Both are ``torch.optim.Optimizer``s on any parameters
(a tabular policy's bets, a network's weights, a Lagrange multiplier); their state is per coordinate and
``state_dict()`` round-trips exactly.

A coordinate whose gradient is not finite is skipped (its state and value untouched) and counted in
``optimizer.skipped``: coin betting has no learning rate to shrink a bad step, so one NaN would otherwise become
a NaN parameter for ever.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import torch
from torch.optim import Optimizer

from torchrl_cmdp.utils import as_hyperparameter


class _CoinBetting(Optimizer):
    """Common parts: the step over every parameter with a gradient (``_init_state``, ``_update``, one coin per
    coordinate); non-finite gradients are skipped per coordinate and counted."""

    def __init__(self, params: Iterable, defaults: dict) -> None:
        super().__init__(params, defaults)
        self.skipped = 0

    @torch.no_grad()
    def step(self, closure: Callable[[], torch.Tensor] | None = None) -> torch.Tensor | None:
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.state[p]
                if not state:
                    self._init_state(p, state, group)
                outcome, finite = self._outcome(p)
                self._update(p, state, group, outcome, finite)
        return loss

    def _init_state(self, p: torch.Tensor, state: dict, group: dict) -> None:
        raise NotImplementedError

    def _update(self, p: torch.Tensor, state: dict, group: dict, outcome: torch.Tensor, finite: torch.Tensor) -> None:
        raise NotImplementedError

    def _outcome(self, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(g̃, finite)``: the coin outcome ``−grad`` (0 where not finite) and where it is finite."""
        grad = p.grad
        if grad.is_sparse:
            raise RuntimeError(f"{type(self).__name__} does not support sparse gradients.")
        finite = torch.isfinite(grad)
        self.skipped += int((~finite).sum())
        return torch.where(finite, -grad, torch.zeros_like(grad)), finite


class KT(_CoinBetting):
    """Krichevsky–Trofimov coin betting, one coin per coordinate (Orabona & Pál 2016).

    ``faithful=True`` (default) is the reference code's CBP policy step (docs/algorithms.md §CBP): the parameter
    *is* the bet ``w`` (its initial value the first bet), wealth ``W₀ = initial_wealth``; at step ``t``::

        g̃ ← max(g̃, 0) where w ≤ 0;   Σg ← Σg + g̃;   W ← W + g̃·w;   w ← Σg · W / t

    ``faithful=False`` is the textbook KT bettor on the offset from the initial point ``x₀``: ``x = x₀ + w``
    with ``w₁ = 0``, no truncation, and ``w_{t+1} = Σg · W / (t + 1)`` (what ``parameterfree.KT`` computes for a
    single coordinate).

    Args:
        params: parameters or parameter groups.
        initial_wealth: ``W₀ > 0`` (the reference code: 1).
        faithful: the reference code's form (see above).
    """

    def __init__(self, params: Iterable, initial_wealth: float = 1.0, faithful: bool = True) -> None:
        wealth = float(as_hyperparameter(initial_wealth, "KT initial_wealth"))
        super().__init__(params, {"initial_wealth": wealth, "faithful": bool(faithful)})

    def _init_state(self, p: torch.Tensor, state: dict, group: dict) -> None:
        state["step"] = torch.zeros((), dtype=torch.long)
        state["sum_outcomes"] = torch.zeros_like(p)
        state["wealth"] = torch.full_like(p, group["initial_wealth"])
        state["origin"] = torch.zeros_like(p) if group["faithful"] else p.detach().clone()

    def _update(self, p: torch.Tensor, state: dict, group: dict, outcome: torch.Tensor, finite: torch.Tensor) -> None:
        state["step"] = state["step"] + 1  # not in place: a loaded state may share its tensors
        new_bet, sum_outcomes, wealth = kt_bet(
            p - state["origin"], outcome, state["sum_outcomes"], state["wealth"], state["step"], group["faithful"]
        )
        state["sum_outcomes"] = torch.where(finite, sum_outcomes, state["sum_outcomes"])
        state["wealth"] = torch.where(finite, wealth, state["wealth"])
        p.copy_(torch.where(finite, state["origin"] + new_bet, p))


def kt_bet(
    bet: torch.Tensor,
    outcome: torch.Tensor,
    sum_outcomes: torch.Tensor,
    wealth: torch.Tensor,
    step: int | torch.Tensor,
    faithful: bool = True,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One KT bet per coordinate, the update :class:`KT` makes (also run by the replayed linear CBP policy,
    :class:`~torchrl_cmdp.modules.linear.ReplayedPolicy`): with the coin outcomes ``g̃`` of step ``t`` (``step``)::

        g̃ ← max(g̃, 0) where w ≤ 0 (faithful);   Σg ← Σg + g̃;   W ← W + g̃·w;   w ← Σg · W / t  (t + 1: textbook)

    Returns the new ``(w, Σg, W)``."""
    if faithful:
        outcome = torch.where(bet <= 0, outcome.clamp_min(0.0), outcome)
    t = torch.as_tensor(step).to(bet.dtype)
    sum_outcomes = sum_outcomes + outcome
    wealth = wealth + outcome * bet
    return sum_outcomes * wealth / (t if faithful else t + 1), sum_outcomes, wealth


class COCOB(_CoinBetting):
    """COCOB-Backprop (Orabona & Tommasi 2017), per coordinate from the initial point ``x₀``::

        L ← max(L, |g|);  G ← G + |g|;  θ ← θ + g̃;  R ← max(R + g̃·(x − x₀), 0)
        x ← x₀ + θ·(L + R) / (L · max(G + L, α·L))

    with ``g = −g̃`` the gradient and ``L₀ = eps`` (``eps = 0``: ``x = x₀`` while ``L = 0``, the reference code's
    dual rule). ``faithful=True`` is the reference code's CBP dual (docs/algorithms.md §CBP): the reward uses
    ``x₀`` in place of the point played, so ``R`` stays 0. With ``faithful=False``, ``eps=1e-8`` and ``alpha=100``
    it computes what ``parameterfree.COCOB`` does.

    Args:
        params: parameters or parameter groups.
        alpha: the warm-up constant ``α > 0`` (Orabona & Tommasi: 100; the paper's CBP dual: 50).
        eps: ``L₀ ≥ 0``.
        faithful: freeze the played point in the reward at ``x₀`` (see above).
    """

    def __init__(self, params: Iterable, alpha: float = 100.0, eps: float = 1e-8, faithful: bool = False) -> None:
        alpha = float(as_hyperparameter(alpha, "COCOB alpha"))
        eps = float(as_hyperparameter(eps, "COCOB eps", low_inclusive=True))
        super().__init__(params, {"alpha": alpha, "eps": eps, "faithful": bool(faithful)})

    def _init_state(self, p: torch.Tensor, state: dict, group: dict) -> None:
        state["origin"] = p.detach().clone()
        state["max_grad"] = torch.full_like(p, group["eps"])
        for name in ("sum_abs_grad", "sum_outcomes", "reward"):
            state[name] = torch.zeros_like(p)

    def _update(self, p: torch.Tensor, state: dict, group: dict, outcome: torch.Tensor, finite: torch.Tensor) -> None:
        origin = state["origin"]
        played = origin if group["faithful"] else p
        L = torch.maximum(state["max_grad"], outcome.abs())
        G = state["sum_abs_grad"] + outcome.abs()
        theta = state["sum_outcomes"] + outcome
        R = (state["reward"] + outcome * (played - origin)).clamp_min(0.0)
        denominator = L * torch.maximum(G + L, group["alpha"] * L)
        tiny = torch.finfo(p.dtype).tiny
        step = torch.where(L > 0, theta * (L + R) / denominator.clamp_min(tiny), torch.zeros_like(p))
        for name, value in (("max_grad", L), ("sum_abs_grad", G), ("sum_outcomes", theta), ("reward", R)):
            state[name] = torch.where(finite, value, state[name])
        p.copy_(torch.where(finite, origin + step, p))
