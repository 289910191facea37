"""Lagrange multipliers ``λ ∈ [0, λ_max]^K`` with pluggable update rules (docs/reference.md §2, §5).

The dual player minimises ``L(π, λ) = J_r + Σ_k λ_k slack_k`` over ``λ ≥ 0``, where
``slack_k = σ_k (J_{c,k} − threshold_k)`` (see :class:`~torchrl_cmdp.constraints.ConstraintSet`), so the
gradient it sees is ``∂L/∂λ = slack``. An update rule maps ``(λ_t, slack_t)`` to an unprojected ``λ_{t+1}``;
:class:`LagrangeMultiplier` projects it onto ``[0, λ_max]``.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable
from typing import Any

import torch
from torch import nn

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.objectives.dual import LagrangeDualLoss, dual_loss_gradient_step
from torchrl_cmdp.utils import as_hyperparameter, check_count, expand_right


class MultiplierUpdateRule(nn.Module):
    """Base class: ``forward(multipliers, slack) -> unprojected new multipliers`` (both ``[*B, K]``).

    Every piece of state a rule keeps is a buffer or in its extra state, so ``state_dict()`` resumes it exactly.
    """

    def reset_state(self, initial: torch.Tensor, constraints: ConstraintSet | None = None) -> None:  # noqa: B027
        """(Re)create any per-coordinate state for multipliers starting at ``initial`` (``[*B, K]``)."""

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError


class ProjectedGradientDescent(MultiplierUpdateRule):
    """``λ ← λ − α_λ · (J_c − b)`` before projection (docs/reference.md §5.1; for a utility ``slack = J_c − b``).

    Args:
        lr: the step size ``α_λ > 0``, a float or one value per batch entry (``[*B]``).
    """

    def __init__(self, lr: float | torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("lr", as_hyperparameter(lr, "dual.lr (alpha_lambda)"))

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        return multipliers - expand_right(self.lr.to(slack), slack.ndim) * slack


class COCOB(MultiplierUpdateRule):
    """COCOB-Backprop coin betting, one coin per constraint (Orabona & Tommasi 2017; docs/reference.md §5.3).

    With input ``g_t = −slack_t`` (``= b − Ĵ_c`` for a utility) and state ``L = G = Reward = θ = 0``, ``w₁ = λ₀``::

        L ← max(L, |g|);  G ← G + |g|;  θ ← θ + g;  Reward ← max(Reward + (w_t − w₁)·g, 0)
        β = θ / (L · max(G + L, α·L));   λ_{t+1} = w₁ + β·(L + Reward)      (β = 0 while L = 0)

    Args:
        alpha: COCOB's only hyperparameter (the paper's tables' "α_λ" for CBP), a float or ``[*B]``.
        faithful: the reference code never updates ``w_t`` (it stays ``w₁``), so ``Reward`` stays 0. ``True``
            (default) reproduces that; ``False`` is textbook COCOB with ``w_t`` the multiplier played at ``t``
            (after projection).
        restart: ``True``: when the slack changes sign (``g_t · g_{t−1} < 0``) the bettor starts afresh from the
            multiplier it plays — ``L = G = Reward = θ = 0``, ``w₁ = λ_t`` — before taking ``g_t``, so slack banked
            while the constraint was loose does not hold ``λ`` at 0 once it is violated (a candidate of issue #43,
            docs/algorithms.md §CBP). ``False`` (default): one bettor for the whole run.
        projected: ``True``: the bettor learns on ``λ ≥ 0`` by the constrained-domain reduction of Cutkosky &
            Orabona (2018, Theorem 3): where its own unprojected bet ``w = w₁ + β·(L + Reward)`` is below 0, it is
            fed ``g̃ = max(g, 0)`` — slack that would push an already-negative bet further down is not banked —
            and its ``Reward`` uses ``w`` (the bettor's own play), not the projected ``λ``. Violations are never
            forgotten, only slack beyond ``λ = 0`` (a candidate of issue #43, docs/algorithms.md §CBP). ``False``
            (default): the unprojected sum, as the reference code.

    COCOB is invariant to the scale of its gradients (``g → c·g``, ``c > 0``, leaves every ``λ_t`` unchanged: ``β·L``
    and ``Reward / L`` are scale-free), so a slack in budget units, ``(Ĉ − d)/d``, plays exactly as ``Ĉ − d``.
    """

    def __init__(
        self, alpha: float | torch.Tensor, faithful: bool = True, restart: bool = False, projected: bool = False
    ) -> None:
        super().__init__()
        self.register_buffer("alpha", as_hyperparameter(alpha, "dual.alpha (COCOB)"))
        self.faithful = faithful
        self.restart = bool(restart)
        self.projected = bool(projected)
        # the last gradient only where it is read: a checkpoint of the one-bettor form stays loadable
        for name in ("max_grad", "sum_abs_grad", "sum_grad", "reward", "initial", *(("last_grad",) * self.restart)):
            self.register_buffer(name, torch.zeros(0))

    def reset_state(self, initial: torch.Tensor, constraints: ConstraintSet | None = None) -> None:
        for name in ("max_grad", "sum_abs_grad", "sum_grad", "reward", *(("last_grad",) * self.restart)):
            setattr(self, name, torch.zeros_like(initial))
        self.initial = initial.clone()

    def bet(self) -> torch.Tensor:
        """The bettor's unprojected play ``w = w₁ + β·(L + Reward)``, ``β = θ / (L · max(G + L, α·L))`` (0 while
        ``L = 0``)."""
        L = self.max_grad
        alpha = expand_right(self.alpha.to(L), L.ndim)
        denominator = L * torch.maximum(self.sum_abs_grad + L, alpha * L)
        beta = torch.where(L > 0, self.sum_grad / denominator.clamp_min(torch.finfo(L.dtype).tiny), 0.0)
        return self.initial + beta * (L + self.reward)

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        g = -slack
        if self.restart:  # a new bettor where the slack's sign flips, from the multiplier played
            flip = g * self.last_grad < 0
            for name in ("max_grad", "sum_abs_grad", "sum_grad", "reward"):
                setattr(self, name, torch.where(flip, 0.0, getattr(self, name)))
            self.initial = torch.where(flip, multipliers, self.initial)
            self.last_grad = g.clone()
        if self.projected:  # Cutkosky & Orabona's reduction onto λ ≥ 0
            w_t = self.bet()
            g = torch.where(w_t < 0, g.clamp_min(0.0), g)
        else:
            w_t = multipliers
        if self.faithful:
            w_t = self.initial
        self.max_grad = torch.maximum(self.max_grad, g.abs())
        self.sum_abs_grad = self.sum_abs_grad + g.abs()
        self.sum_grad = self.sum_grad + g
        self.reward = (self.reward + (w_t - self.initial) * g).clamp_min(0.0)
        return self.bet()


class PIDLagrangian(MultiplierUpdateRule):
    """PID control of ``λ`` (Stooke, Achiam & Abbeel 2020; OmniSafe's ``PIDLagrangian``; docs/algorithms.md §dual).

    With the error ``δ = Ĉ − d = −slack`` and the cost-form value ``Ĉ = d − slack`` (a utility ``J ≥ b`` reads
    ``Ĉ = −J``, ``d = −b``), each step::

        I ← max(0, I + k_i δ);   P ← a_p P + (1 − a_p) δ;   D_ema ← a_d D_ema + (1 − a_d) Ĉ
        D = max(0, D_ema − D_ema[oldest of the last d_delay])
        λ = max(0, k_p P + I + k_d D)       (then projected onto [0, λ_max] by the multiplier)

    The history starts as ``[0]`` and holds at most ``d_delay`` values, as OmniSafe's deque; ``I₀`` is the
    multiplier's initial value (OmniSafe: 0.001). Defaults are OmniSafe's CPPOPID ones.
    """

    def __init__(
        self,
        k_p: float = 0.1,
        k_i: float = 0.01,
        k_d: float = 0.01,
        d_delay: int = 10,
        p_ema: float = 0.95,
        d_ema: float = 0.95,
    ) -> None:
        super().__init__()
        for name, value in (("k_p", k_p), ("k_i", k_i), ("k_d", k_d)):
            self.register_buffer(name, as_hyperparameter(value, name, low_inclusive=True))
        for name, value in (("p_ema", p_ema), ("d_ema", d_ema)):
            self.register_buffer(name, as_hyperparameter(value, name, high=1.0, low_inclusive=True))
        self.d_delay = check_count(d_delay, "d_delay")
        for name in ("integral", "p_value", "d_value", "history", "filled", "cost_threshold"):
            self.register_buffer(name, torch.zeros(0))

    def reset_state(self, initial: torch.Tensor, constraints: ConstraintSet | None = None) -> None:
        if constraints is None:
            raise ValueError("PIDLagrangian needs the constraints (it is given them by LagrangeMultiplier).")
        self.integral = initial.clone()
        self.p_value = torch.zeros_like(initial)
        self.d_value = torch.zeros_like(initial)
        self.history = torch.zeros(self.d_delay, *initial.shape, dtype=initial.dtype, device=initial.device)
        self.filled = torch.ones((), dtype=torch.long, device=initial.device)
        self.cost_threshold = constraints.as_cost().thresholds(initial).clone()

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        delta = -slack
        cost = self.cost_threshold.to(slack) - slack
        k_p, k_i, k_d, a_p, a_d = (b.to(slack) for b in (self.k_p, self.k_i, self.k_d, self.p_ema, self.d_ema))
        self.integral = (self.integral + k_i * delta).clamp_min(0.0)
        self.p_value = a_p * self.p_value + (1 - a_p) * delta
        self.d_value = a_d * self.d_value + (1 - a_d) * cost
        derivative = (self.d_value - self.history[0]).clamp_min(0.0)
        n = int(self.filled)
        if n < self.d_delay:
            self.history[n] = self.d_value
            self.filled = self.filled + 1
        else:
            self.history = torch.cat([self.history[1:], self.d_value.unsqueeze(0)])
        return (k_p * self.p_value + self.integral + k_d * derivative).clamp_min(0.0)


class FixedMultiplier(MultiplierUpdateRule):
    """``λ`` stays at its initial value: for methods with no multiplier in the mix (CPO's constraints are in its
    step; docs/algorithms.md §CPO)."""

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        return multipliers


class CRPOSwitch(MultiplierUpdateRule):
    """CRPO's selection (Xu, Liang & Lan 2021; OmniSafe's CRPO; docs/algorithms.md §CRPO): no multiplier, a switch.

    With ``violation_k = −slack_k`` (``Ĉ_k − d_k`` for a cost): if every ``violation_k ≤ tolerance`` the output is
    ``0`` (the primal step follows the reward), else the indicator ``e_k`` of the most violated constraint (the
    step follows that constraint alone). Read with ``LagrangianAdvantage(switch=True)``; ``λ_max`` must be ≥ 1.

    Args:
        tolerance: ``η ≥ 0`` in the constraints' units (OmniSafe: 2.0 on a budget of 25).
    """

    def __init__(self, tolerance: float) -> None:
        super().__init__()
        self.register_buffer("tolerance", as_hyperparameter(tolerance, "CRPO tolerance", low_inclusive=True))

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        violation = -slack
        worst = violation.argmax(-1, keepdim=True)
        selected = torch.zeros_like(violation).scatter_(-1, worst, 1.0)
        beyond = (violation.amax(-1, keepdim=True) > self.tolerance.to(violation)).to(violation)
        return selected * beyond


class OptimizerRule(MultiplierUpdateRule):
    """Drives ``λ`` with any ``torch.optim`` optimiser on :class:`~torchrl_cmdp.objectives.LagrangeDualLoss`
    ``λ · slack`` (``= −λ·(Ĉ − d)`` for a cost): OmniSafe's ``Lagrange`` uses Adam with lr 0.035; COCOB gives CBP's
    dual (docs/algorithms.md §dual).

    The optimiser sees ``λ`` as played (after projection), so its gradient is ``slack``; its state (Adam's
    moments, step count) is in ``state_dict()``.

    Args:
        optimizer: a factory ``params -> torch.optim.Optimizer`` (e.g. ``functools.partial(torch.optim.Adam,
            lr=0.035)``); default Adam with lr 0.035.
    """

    def __init__(self, optimizer: Callable[[list[torch.Tensor]], torch.optim.Optimizer] | None = None) -> None:
        super().__init__()
        self.make_optimizer = optimizer if optimizer is not None else _default_lambda_optimizer
        self.loss = LagrangeDualLoss()
        self.register_buffer("parameter", torch.zeros(0))
        self.optimizer = self.make_optimizer([self.parameter])

    def reset_state(self, initial: torch.Tensor, constraints: ConstraintSet | None = None) -> None:
        self.parameter = initial.clone()
        self.optimizer = self.make_optimizer([self.parameter])

    def forward(self, multipliers: torch.Tensor, slack: torch.Tensor) -> torch.Tensor:
        self.parameter.copy_(multipliers)
        self.parameter.requires_grad_(True)
        dual_loss_gradient_step(self.loss, self.optimizer, self.parameter, slack)
        self.parameter.requires_grad_(False)
        return self.parameter.clone()

    def _apply(self, fn: Callable, recurse: bool = True) -> OptimizerRule:  # type: ignore[override]
        """``.to(device)`` replaces the buffer: rebuild the optimiser on the new tensor, keeping its state."""
        state = copy.deepcopy(self.optimizer.state_dict())
        super()._apply(fn, recurse)
        self.optimizer = self.make_optimizer([self.parameter])
        self.optimizer.load_state_dict(state)
        return self

    def get_extra_state(self) -> Any:  # copies: an optimiser's state_dict holds its live moment tensors
        return {"optimizer": copy.deepcopy(self.optimizer.state_dict())}

    def set_extra_state(self, state: Any) -> None:
        self.optimizer = self.make_optimizer([self.parameter])
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))


def _default_lambda_optimizer(params: list[torch.Tensor]) -> torch.optim.Optimizer:
    return torch.optim.Adam(params, lr=0.035)


class LagrangeMultiplier(nn.Module):
    """A vector of Lagrange multipliers ``λ[*B, K]`` projected onto ``[0, λ_max]`` after every update.

    Args:
        constraints: the declared constraints (``K = len(constraints)``).
        rule: the update rule (:class:`ProjectedGradientDescent` or :class:`COCOB`).
        max_multiplier: ``λ_max`` (float or ``[K]``, ``math.inf`` allowed); the paper uses ``2U``
            (``2 * exact.lp.dual_bound(model)``); kept as the buffer ``max_value``.
        batch_shape: the batch of independent problems ``B``.
        initial_multiplier: ``λ₀ ≥ 0`` (the reference code: 1); clipped to ``λ_max`` with a warning where it exceeds
            it.

    ``state_dict()`` holds ``λ``, ``λ_max`` and the rule's hyperparameters and state.
    """

    def __init__(
        self,
        constraints: ConstraintSet,
        rule: MultiplierUpdateRule,
        max_multiplier: float | torch.Tensor,
        batch_shape: tuple[int, ...] = (),
        *,
        initial_multiplier: float,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        self.constraints = constraints
        K = len(constraints)
        max_value = as_hyperparameter(max_multiplier, "max_multiplier (lambda_max)", dtype=dtype, high_inclusive=True)
        if max_value.ndim > 1 or max_value.numel() not in (1, K):
            raise ValueError(f"max_multiplier must be a float or have {K} entries, got shape {tuple(max_value.shape)}.")
        max_value = max_value.expand(K).clone()
        init = float(as_hyperparameter(initial_multiplier, "initial_multiplier (lambda_0)", low_inclusive=True))
        if (init > max_value).any():
            warnings.warn(
                f"the initial multiplier lambda_0 = {init} exceeds lambda_max = {max_value.tolist()}: clipped to "
                "lambda_max (set initial_multiplier, or max_multiplier, to silence this).",
                stacklevel=2,
            )
        init_t = torch.minimum(torch.full((*batch_shape, K), init, dtype=dtype), max_value)
        self.register_buffer("max_value", max_value)
        self.register_buffer("value", init_t)
        self.rule = rule
        rule.reset_state(init_t, constraints)

    @torch.no_grad()
    def project(self, multipliers: torch.Tensor) -> torch.Tensor:
        return torch.minimum(multipliers.clamp_min(0.0), self.max_value.to(multipliers))

    @torch.no_grad()
    def step(self, constraint_values: torch.Tensor) -> torch.Tensor:
        """One dual step from the (estimated) constraint values ``J_c[*B, K]``; returns the new ``λ``."""
        if not torch.isfinite(constraint_values).all():
            raise ValueError(f"constraint_values must be finite, got {constraint_values.tolist()}.")
        slack = self.constraints.slack(constraint_values.to(self.value))
        self.value = self.project(self.rule(self.value, slack))
        return self.value
