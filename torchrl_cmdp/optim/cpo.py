"""CPO's step: the natural-gradient trust region with linearised cost constraints and a recovery step (Achiam, Held,
Tamar & Abbeel 2017; docs/algorithms.md §CPO).

With ``H`` the Fisher (the Hessian of the mean KL), ``g`` the reward surrogate's gradient, ``b_k`` the gradient of
constraint ``k``'s linearised episode cost and ``c_k = Ĉ_k − d_k`` its violation, one step solves

    max_x gᵀx   s.t.   c_k + b_kᵀx ≤ 0  (k = 1..K),   ½ xᵀHx ≤ δ

through its dual in ``(λ, ν)``: with ``q = gᵀH⁻¹g``, ``r = BᵀH⁻¹g`` and ``S = BᵀH⁻¹B``,
``x* = H⁻¹(g − Bν*)/λ*``, ``λ* = √((q − 2rᵀν* + ν*ᵀSν*)/(2δ))`` and
``ν* = argmin_{ν ≥ 0} √(2δ (q − 2rᵀν + νᵀSν)) − νᵀc``. When no ``x`` of the trust region satisfies the
linearised constraints (the minimum of ``½xᵀHx`` over them exceeds ``δ``), the recovery step is the least-norm
feasible direction scaled to the trust region's boundary — for one constraint Achiam's ``−√(2δ/s) H⁻¹b``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import torch

from torchrl_cmdp.optim.natural_gradient import NaturalGradient
from torchrl_cmdp.optim.trust_region import TrustRegionProblem
from torchrl_cmdp.utils import expand_right

_TIGHT = {"ftol": 1e-15, "gtol": 1e-12, "maxiter": 1000}


def cpo_dual(q: float, r: np.ndarray, S: np.ndarray, c: np.ndarray, delta: float) -> tuple[str, float, np.ndarray]:
    """Solve CPO's dual for one problem: ``(case, λ, ν)`` with ``case`` ``"feasible"`` (``x = H⁻¹(g − Bν)/λ``) or
    ``"recovery"`` (``λ = 0``; ``x = −H⁻¹Bν`` is then scaled to the trust region by the caller).

    Args:
        q: ``gᵀH⁻¹g``.
        r: ``BᵀH⁻¹g`` (``[K]``).
        S: ``BᵀH⁻¹B`` (``[K, K]``).
        c: the violations ``Ĉ_k − d_k`` (``[K]``; ≤ 0 where satisfied).
        delta: the trust region's radius ``δ``.
    """
    from scipy.optimize import minimize  # here: scipy.optimize costs every process ~0.7 s at import

    r, S, c = np.asarray(r, float), np.asarray(S, float), np.asarray(c, float)
    K = len(c)
    bounds = [(0.0, None)] * K
    # feasibility: min ½xᵀHx s.t. c + Bᵀx ≤ 0 has the dual max_{ν≥0} νᵀc − ½νᵀSν (x = −H⁻¹Bν)
    if (c > 0).any():
        least = minimize(lambda v: 0.5 * v @ S @ v - v @ c, np.maximum(c, 0.0), jac=lambda v: S @ v - c,
                         bounds=bounds, method="L-BFGS-B", options=_TIGHT)  # fmt: skip
        if -least.fun > delta:  # even the least-norm feasible step leaves the trust region: recover
            return "recovery", 0.0, least.x

    def dual(v: np.ndarray) -> tuple[float, np.ndarray]:
        quad = max(q - 2 * r @ v + v @ S @ v, 1e-30)
        root = np.sqrt(2 * delta * quad)
        return root - v @ c, delta * (-2 * r + 2 * S @ v) / root - c

    nu = minimize(dual, np.zeros(K), jac=True, bounds=bounds, method="L-BFGS-B", options=_TIGHT).x
    lam = float(np.sqrt(max(q - 2 * r @ nu + nu @ S @ nu, 0.0) / (2 * delta)))
    return "feasible", lam, nu


#: what the linearised episode cost ``T · mean_i r_i Ā_{c,i}`` takes as ``T`` (docs/algorithms.md §CPO)
COST_HORIZONS = ("episode_length", "steps", "per_step")


class CPOStep(NaturalGradient):
    """The CPO update on a policy's parameters (docs/algorithms.md §CPO): ``K + 1`` conjugate-gradient solves
    (``H⁻¹g``, ``H⁻¹b_k``), :func:`cpo_dual` per problem, then :meth:`NaturalGradient.line_search`, accepting a
    point where ``KL̄ ≤ δ``, every linearised constraint holds (``Δcost_k ≤ max(−c_k, 0)``) and — while every
    constraint is satisfied — the reward loss decreases (OmniSafe's acceptance test). Hyperparameters as
    :class:`NaturalGradient`'s (δ = ``max_kl``), and

    Args:
        cost_horizon: the ``T`` that turns a per-step mean into an episode cost: ``"episode_length"`` (Achiam's
            ``c / EpLen``: the mean length of the episodes that ended in the batch), ``"steps"`` (the steps per
            env of the batch, which overstates the change of a shorter episode's cost) or ``"per_step"`` (``T = 1``:
            OmniSafe's CPO, whose per-step surrogate ``mean_i r_i A_{c,i}`` is held against the episode-scale
            ``c``, so a violated constraint all but always takes the recovery step).
    """

    def __init__(self, params: Iterable, *, cost_horizon: str = "episode_length", **trust_region: Any) -> None:
        super().__init__(params, **trust_region)
        if cost_horizon not in COST_HORIZONS:
            raise ValueError(f"actor_optimizer.cost_horizon must be one of {COST_HORIZONS}, got {cost_horizon!r}.")
        self.cost_horizon = cost_horizon

    def horizon(self, episode_length: torch.Tensor, steps: int) -> torch.Tensor:
        """Per problem, the ``T`` of the linearised episode cost (``[*P]``): ``steps``; 1 with ``cost_horizon=
        "per_step"``; with ``"episode_length"`` the mean ``episode_length`` (``steps`` where no episode ended, NaN)."""
        if self.cost_horizon == "per_step":
            return torch.ones_like(episode_length)
        steps_t = torch.full_like(episode_length, float(steps))
        if self.cost_horizon == "steps":
            return steps_t
        return torch.where(torch.isfinite(episode_length), episode_length, steps_t)

    def step(self, problem: TrustRegionProblem) -> dict[str, torch.Tensor]:  # type: ignore[override]
        """One CPO step on ``problem``: its ``loss`` (the per-problem reward loss ``[*P]``), ``kl``, ``cost`` (the
        per-step linearised costs ``[*P, K]``, turned into episode costs by :meth:`horizon`: their change
        estimates the change of ``Ĉ``) and ``violation`` (``Ĉ − d``, ``[*P, K]``).

        Returns per problem ``accepted``, ``step_fraction``, ``kl`` and ``recovery`` (where the step recovered).
        """
        if problem.cost is None or problem.violation is None:
            raise ValueError("CPOStep needs the problem's linearised costs and violations (cost, violation).")
        loss_fn, kl_fn, violation = problem.loss, problem.kl, problem.violation
        episode_length = problem.episode_length
        if episode_length is None:  # no episode statistics: the steps of the batch
            episode_length = torch.full(violation.shape[:-1], float("nan"), dtype=torch.float64)
        T = self.horizon(episode_length, problem.steps or 1).to(violation).unsqueeze(-1)

        def cost_fn() -> torch.Tensor:
            return T * problem.cost()

        delta = self.param_groups[0]["max_kl"]
        params = self._params
        loss, costs = loss_fn(), cost_fn()
        K = costs.shape[-1]
        kl_grads = self.kl_gradients(problem.fisher)
        g = [-x.detach() for x in torch.autograd.grad(loss.sum(), params)]
        b = [[x.detach() for x in torch.autograd.grad(costs[..., k].sum(), params, retain_graph=True)]
             for k in range(K)]  # fmt: skip
        Hg, Hb = self.solve(kl_grads, g), [self.solve(kl_grads, bk) for bk in b]
        q = self._dot(g, Hg)
        r = torch.stack([self._dot(g, h) for h in Hb], -1)
        S = torch.stack([torch.stack([self._dot(bi, h) for h in Hb], -1) for bi in b], -2)
        shape = q.shape
        c = violation.detach().to(q).reshape(*shape, K)
        lam, nu, recovery = [], [], []
        for qi, ri, Si, ci in zip(q.reshape(-1), r.reshape(-1, K), S.reshape(-1, K, K), c.reshape(-1, K), strict=True):
            case, lam_i, nu_i = cpo_dual(float(qi), ri.cpu().numpy(), Si.cpu().numpy(), ci.cpu().numpy(), delta)
            lam.append(lam_i), nu.append(nu_i), recovery.append(case == "recovery")
        lam_t = torch.tensor(lam, dtype=q.dtype).reshape(shape)
        nu_t = torch.as_tensor(np.stack(nu), dtype=q.dtype).reshape(*shape, K)
        rec_t = torch.tensor(recovery).reshape(shape)
        # feasible: x = (H⁻¹g − Σ_k ν_k H⁻¹b_k)/λ; recovery: −Σ_k ν_k H⁻¹b_k scaled to ½xᵀHx = δ
        away = [sum(parts) for parts in zip(*(self._scale(nu_t[..., k], Hb[k]) for k in range(K)), strict=True)]
        inverse_lam = torch.where(lam_t > 0, 1.0 / lam_t.clamp_min(1e-30), torch.zeros_like(lam_t))
        feasible = self._scale(inverse_lam, [hg - a for hg, a in zip(Hg, away, strict=True)])
        away_norm = self._dot(away, self._fvp(kl_grads, away))
        rec_scale = torch.where(away_norm > 0, (2 * delta / away_norm.clamp_min(1e-30)).sqrt(), 0.0)
        recover = self._scale(-rec_scale, away)
        full = [torch.where(expand_right(rec_t, f.ndim), rx, f) for f, rx in zip(feasible, recover, strict=True)]
        loss_old, costs_old = loss.detach(), costs.detach()
        allowed = (-c).clamp_min(0.0)
        violated = (c > 0).any(-1)

        def acceptable() -> torch.Tensor:
            new_loss, new_costs = loss_fn().detach(), cost_fn().detach()
            finite = torch.isfinite(new_loss) & torch.isfinite(new_costs).all(-1)
            within = ((new_costs - costs_old) <= allowed).all(-1)
            return finite & within & ((new_loss < loss_old) | violated)  # a violating policy may trade reward

        result = self.line_search(full, kl_fn, acceptable, shape, "CPO")
        result["recovery"] = rec_t
        return result
