"""Lagrange multipliers ``λ ∈ [0, λ_max]^K`` with pluggable update rules (SPEC §2, §5).

The dual player minimises ``L(π, λ) = J_r + Σ_k λ_k slack_k`` over ``λ ≥ 0``, where
``slack_k = σ_k (J_{c,k} − threshold_k)`` (see :class:`~torchrl_cmdp.constraints.ConstraintSet`), so the
gradient it sees is ``∂L/∂λ = slack``. An update rule maps ``(λ_t, slack_t)`` to an unprojected ``λ_{t+1}``;
:class:`LagrangeMultiplier` projects it onto ``[0, λ_max]``.
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.utils import as_hyperparameter, expand_right


class MultiplierUpdateRule(nn.Module):
    """Base class: ``forward(multipliers, slack) -> unprojected new multipliers`` (both ``[*B, K]``)."""

    def reset_state(self, initial: torch.Tensor) -> None:  # noqa: B027 - optional hook
        """(Re)create any per-coordinate state for multipliers starting at ``initial`` (``[*B, K]``)."""

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError


class ProjectedGradientDescent(MultiplierUpdateRule):
    """``λ ← λ − α_λ · (J_c − b)`` before projection (SPEC §5.1; for a utility ``slack = J_c − b``).

    Args:
        lr: the step size ``α_λ > 0``, a float or one value per batch entry (``[*B]``).
    """

    def __init__(self, lr: float | torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("lr", as_hyperparameter(lr, "multiplier lr (alpha_lambda)"))

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        return multipliers - expand_right(self.lr.to(slack), slack.ndim) * slack


class COCOB(MultiplierUpdateRule):
    """COCOB-Backprop coin betting, one coin per constraint (Orabona & Tommasi 2017; SPEC §5.3).

    With input ``g_t = −slack_t`` (``= b − Ĵ_c`` for a utility) and state ``L = G = Reward = θ = 0``, ``w₁ = λ₀``::

        L ← max(L, |g|);  G ← G + |g|;  θ ← θ + g;  Reward ← max(Reward + (w_t − w₁)·g, 0)
        β = θ / (L · max(G + L, α·L));   λ_{t+1} = w₁ + β·(L + Reward)      (β = 0 while L = 0)

    Args:
        alpha: COCOB's only hyperparameter (the seed tables' "α_λ" for CBP), a float or ``[*B]``.
        faithful: the seed code never updates ``w_t`` (it stays ``w₁``), so ``Reward`` stays 0. ``True``
            (default) reproduces that; ``False`` is textbook COCOB with ``w_t`` the multiplier played at ``t``
            (after projection).
    """

    def __init__(self, alpha: float | torch.Tensor, faithful: bool = True) -> None:
        super().__init__()
        self.register_buffer("alpha", as_hyperparameter(alpha, "COCOB alpha"))
        self.faithful = faithful
        for name in ("max_grad", "sum_abs_grad", "sum_grad", "reward", "initial"):
            self.register_buffer(name, torch.zeros(0))

    def reset_state(self, initial: torch.Tensor) -> None:
        for name in ("max_grad", "sum_abs_grad", "sum_grad", "reward"):
            setattr(self, name, torch.zeros_like(initial))
        self.initial = initial.clone()

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        g = -slack
        w_t = self.initial if self.faithful else multipliers
        self.max_grad = torch.maximum(self.max_grad, g.abs())
        self.sum_abs_grad = self.sum_abs_grad + g.abs()
        self.sum_grad = self.sum_grad + g
        self.reward = (self.reward + (w_t - self.initial) * g).clamp_min(0.0)
        L = self.max_grad
        alpha = expand_right(self.alpha.to(g), g.ndim)
        denominator = L * torch.maximum(self.sum_abs_grad + L, alpha * L)
        beta = torch.where(L > 0, self.sum_grad / denominator.clamp_min(torch.finfo(g.dtype).tiny), 0.0)
        return self.initial + beta * (L + self.reward)


class LagrangeMultiplier(nn.Module):
    """A vector of Lagrange multipliers ``λ[*B, K]`` projected onto ``[0, λ_max]`` after every update.

    Args:
        constraints: the declared constraints (``K = len(constraints)``).
        rule: the update rule (:class:`ProjectedGradientDescent` or :class:`COCOB`).
        max_value: ``λ_max`` (float or ``[K]``); the seed uses ``2U`` (see :meth:`from_model`).
        batch_shape: the batch of independent problems ``B``.
        init: ``λ₀`` (the seed: 1).

    ``state_dict()`` holds ``λ``, ``λ_max`` and the rule's hyperparameters and state.
    """

    def __init__(
        self,
        constraints: ConstraintSet,
        rule: MultiplierUpdateRule,
        max_value: float | torch.Tensor,
        batch_shape: tuple[int, ...] = (),
        init: float = 1.0,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        self.constraints = constraints
        K = len(constraints)
        max_value = as_hyperparameter(max_value, "max_value (lambda_max)", dtype=dtype)
        if max_value.ndim > 1 or max_value.numel() not in (1, K):
            raise ValueError(f"max_value must be a float or have {K} entries, got shape {tuple(max_value.shape)}.")
        max_value = max_value.expand(K).clone()
        init_t = torch.full((*batch_shape, K), float(init), dtype=dtype)
        if not float(init) >= 0.0 or (init_t > max_value).any():
            raise ValueError(f"init must be in [0, max_value={max_value.tolist()}], got {init}.")
        self.register_buffer("max_value", max_value)
        self.register_buffer("value", init_t)
        self.rule = rule
        rule.reset_state(init_t)

    @classmethod
    def from_model(
        cls,
        model: TabularCMDP,
        rule: MultiplierUpdateRule,
        batch_shape: tuple[int, ...] = (),
        init: float = 1.0,
    ) -> LagrangeMultiplier:
        """``λ_max = 2U`` with ``U`` the dual bound of the model (SPEC §2: every algorithm projects on [0, 2U])."""
        from torchrl_cmdp.exact.lp import dual_bound

        return cls(model.constraints, rule, 2.0 * dual_bound(model), batch_shape=batch_shape, init=init)

    @torch.no_grad()
    def project(self, multipliers: torch.Tensor) -> torch.Tensor:
        return torch.minimum(multipliers.clamp_min(0.0), self.max_value.to(multipliers))

    @torch.no_grad()
    def step(self, constraint_values: torch.Tensor) -> torch.Tensor:
        """One dual step from the (estimated) constraint values ``J_c[*B, K]``; returns the new ``λ``."""
        slack = self.constraints.slack(constraint_values.to(self.value))
        self.value = self.project(self.rule(self.value, slack))
        return self.value
