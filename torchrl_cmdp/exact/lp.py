"""Linear programs over occupancy measures: the CMDP optimum, Slater slack and the dual bound (docs/reference.md §2).

The unnormalised occupancy ``μ(s, a) ≥ 0`` of any policy satisfies the flow constraints
``Σ_a μ(s, a) − γ Σ_{s', a'} P(s | s', a') μ(s', a') = ρ(s)``; then ``J_x(π) = Σ μ x`` for any signal ``x``
and ``π(a|s) = μ(s, a) / Σ_a μ(s, a)``. Solved with scipy's HiGHS.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from torchrl_cmdp.envs.tabular import TabularCMDP

#: HiGHS tolerances tighter than its 1e-7 defaults, so the optimum is exact to ~1e-10 (docs/reference.md §2: exact
#: values).
_HIGHS_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


class InfeasibleConstraintError(ValueError):
    """The constraint thresholds admit no (strictly) feasible policy."""


@dataclass(frozen=True)
class CMDPSolution:
    """The constrained optimum: ``J_r(π*)``, ``J_c(π*)``, the optimal policy and its occupancy."""

    value: float
    constraint_values: torch.Tensor
    policy: torch.Tensor
    occupancy: torch.Tensor


def _flow_constraints(model: TabularCMDP) -> tuple[np.ndarray, np.ndarray]:
    S, A = model.n_states, model.n_actions
    P = model.P.detach().cpu().double().numpy().reshape(S * A, S)
    A_eq = np.kron(np.eye(S), np.ones((1, A))) - model.gamma * P.T
    return A_eq, model.rho.detach().cpu().double().numpy()


def _signals(model: TabularCMDP) -> tuple[np.ndarray, np.ndarray]:
    S, A, K = model.n_states, model.n_actions, model.n_constraints
    r = model.reward.detach().cpu().double().numpy().reshape(S * A)
    c = model.cost.detach().cpu().double().numpy().reshape(S * A, K)
    return r, c


def _solve(c_obj, A_ub, b_ub, A_eq, b_eq, what: str) -> np.ndarray:
    res = _linprog(
        c_obj,
        A_ub=A_ub,
        b_ub=b_ub,
        A_eq=A_eq,
        b_eq=b_eq,
        bounds=(0, None),
        method="highs",
        options=_HIGHS_OPTIONS,
    )
    if res.status == 2:
        raise InfeasibleConstraintError(f"{what}: the LP is infeasible ({res.message}).")
    if res.status != 0:
        raise RuntimeError(f"{what}: HiGHS failed with status {res.status}: {res.message}")
    return res.x


def _policy_from_occupancy(mu: np.ndarray, S: int, A: int) -> torch.Tensor:
    mu = torch.as_tensor(mu, dtype=torch.float64).reshape(S, A).clamp_min(0.0)
    mass = mu.sum(-1, keepdim=True)
    return torch.where(mass > 0, mu / mass.clamp_min(1e-300), torch.full_like(mu, 1.0 / A))


def best_constraint_values(model: TabularCMDP) -> torch.Tensor:
    """Per constraint, the best value any policy reaches alone: ``max J_c`` (utility) or ``min J_c`` (cost)."""
    A_eq, b_eq = _flow_constraints(model)
    _, c = _signals(model)
    best = []
    for k, con in enumerate(model.constraints):
        mu = _solve(-con.sign * c[:, k], None, None, A_eq, b_eq, f"best value of constraint {con.name!r}")
        best.append(float(c[:, k] @ mu))
    return torch.tensor(best, dtype=torch.float64)


def slater_slack(model: TabularCMDP) -> torch.Tensor:
    """Per-constraint Slater slack ``ξ_k = σ_k·(best J_{c,k} − threshold_k)`` (docs/reference.md §2)."""
    return model.constraints.slack(best_constraint_values(model))


def joint_slater_slack(model: TabularCMDP) -> float:
    """``max_π min_k σ_k (J_{c,k}(π) − threshold_k)``: positive iff one policy satisfies all strictly."""
    A_eq, b_eq = _flow_constraints(model)
    _, c = _signals(model)
    n = c.shape[0]
    signs = model.constraints.signs().numpy()
    thresholds = model.constraints.thresholds().numpy()
    # variables [μ, t]: maximise t  s.t.  t − σ_k (c_kᵀ μ − threshold_k) ≤ 0
    A_ub = np.hstack([-(signs[:, None] * c.T), np.ones((len(signs), 1))])
    b_ub = -signs * thresholds
    A_eq_t = np.hstack([A_eq, np.zeros((A_eq.shape[0], 1))])
    objective = np.zeros(n + 1)
    objective[-1] = -1.0
    res = _linprog(
        objective,
        A_ub=A_ub,
        b_ub=b_ub,
        A_eq=A_eq_t,
        b_eq=b_eq,
        bounds=[(0, None)] * n + [(None, None)],
        method="highs",
        options=_HIGHS_OPTIONS,
    )
    if res.status != 0:
        raise RuntimeError(f"joint Slater LP failed with status {res.status}: {res.message}")
    return float(res.x[-1])


def check_strictly_feasible(model: TabularCMDP) -> None:
    """Raise :class:`InfeasibleConstraintError` unless some policy satisfies every constraint strictly."""
    per_constraint = slater_slack(model)
    best = best_constraint_values(model)
    for k, con in enumerate(model.constraints):
        if per_constraint[k] <= 0:
            bound = "max" if con.sense == "utility" else "min"
            raise InfeasibleConstraintError(
                f"constraint {con.name!r} ({con.sense}) has threshold {con.threshold} but the {bound} value any "
                f"policy reaches at gamma={model.gamma} is {best[k].item():.6g}: no strictly feasible policy "
                f"(Slater slack {per_constraint[k].item():.3g} <= 0). Choose a threshold "
                f"{'below' if con.sense == 'utility' else 'above'} {best[k].item():.6g}."
            )
    joint = joint_slater_slack(model)
    if joint <= 0:
        raise InfeasibleConstraintError(
            f"each constraint is satisfiable alone, but no single policy satisfies all of "
            f"{model.constraints.names} strictly at gamma={model.gamma} (joint slack {joint:.3g} <= 0)."
        )


def dual_bound(model: TabularCMDP) -> torch.Tensor:
    """``U_k = 1 / ((1 − γ) ξ_k)`` per constraint (docs/reference.md §2); raises if a constraint is not strictly
    feasible."""
    check_strictly_feasible(model)
    return 1.0 / ((1.0 - model.gamma) * slater_slack(model))


def solve_unconstrained(model: TabularCMDP) -> float:
    """``max_π J_r(π)`` ignoring the constraints."""
    A_eq, b_eq = _flow_constraints(model)
    r, _ = _signals(model)
    return float(r @ _solve(-r, None, None, A_eq, b_eq, "unconstrained MDP"))


def solve_cmdp(model: TabularCMDP) -> CMDPSolution:
    """``max_μ Σ μ r`` s.t. the flow constraints and ``σ_k (Σ μ c_k − threshold_k) ≥ 0`` (docs/reference.md §2),
    exactly."""
    A_eq, b_eq = _flow_constraints(model)
    r, c = _signals(model)
    signs = model.constraints.signs().numpy()
    thresholds = model.constraints.thresholds().numpy()
    try:
        mu = _solve(-r, -(signs[:, None] * c.T), -signs * thresholds, A_eq, b_eq, "CMDP")
    except InfeasibleConstraintError as err:
        raise InfeasibleConstraintError(
            f"no policy satisfies the constraints {list(model.constraints)} at gamma={model.gamma}."
        ) from err
    occupancy = torch.as_tensor(mu, dtype=torch.float64).reshape(model.n_states, model.n_actions)
    return CMDPSolution(
        value=float(r @ mu),
        constraint_values=torch.as_tensor(c.T @ mu, dtype=torch.float64),
        policy=_policy_from_occupancy(mu, model.n_states, model.n_actions),
        occupancy=occupancy,
    )


def _linprog(*args: Any, **kwargs: Any) -> Any:
    """scipy's ``linprog``, imported when an LP is solved (scipy.optimize costs every process ~0.6 s at import)."""
    from scipy.optimize import linprog

    return linprog(*args, **kwargs)
