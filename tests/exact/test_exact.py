import itertools

import numpy as np
import pytest
import torch

from tests.conftest import random_cmdp
from torchrl_cmdp.constraints import Constraint, ConstraintSet
from torchrl_cmdp.envs import gridworld_model
from torchrl_cmdp.exact import (
    InfeasibleConstraintError,
    best_constraint_values,
    check_strictly_feasible,
    dual_bound,
    evaluate_policies,
    slater_slack,
    solve_cmdp,
    solve_unconstrained,
)

# docs/reference.md §2's table: γ, b, J_r(π*), unconstrained max J_r, max J_c, U
SPEC_TABLE = [
    (0.9, 1.5, 1.65272, 1.7329, 2.5573, 9.458),
    (0.8, 0.7, 0.73097, 0.7680, 0.9875, 17.394),
    (0.7, 0.38, 0.44433, 0.4635, 0.5144, 24.807),
]


@pytest.mark.parametrize("gamma,b,j_star,j_unc,max_jc,U", SPEC_TABLE)
def test_gridworld_lp_matches_the_spec_table(gamma, b, j_star, j_unc, max_jc, U):
    model = gridworld_model(gamma)
    assert model.constraints[0].threshold == b
    solution = solve_cmdp(model)
    assert solution.value == pytest.approx(j_star, abs=5e-6)
    assert solve_unconstrained(model) == pytest.approx(j_unc, abs=5e-5)
    assert best_constraint_values(model).item() == pytest.approx(max_jc, abs=5e-5)
    assert dual_bound(model).item() == pytest.approx(U, abs=5e-4)
    # the LP's policy, evaluated exactly, attains J* and is feasible
    values = evaluate_policies(model, solution.policy)
    assert values["j_reward"].item() == pytest.approx(solution.value, abs=1e-9)
    assert values["j_cost"].item() >= b - 1e-9


def test_gridworld_optimum_is_stochastic_in_state_2():
    policy = solve_cmdp(gridworld_model(0.9)).policy
    assert policy[2].tolist() == pytest.approx([0.287, 0.713, 0.0, 0.0], abs=1e-3)


def _numpy_values(model, probs):
    """Reference evaluation: plain numpy, one policy at a time."""
    P, r, c = model.P.numpy(), model.reward.numpy(), model.cost.numpy()[..., 0]
    P_pi = np.einsum("sa,sat->st", probs, P)
    A = np.eye(len(P)) - model.gamma * P_pi
    v_r = np.linalg.solve(A, (probs * r).sum(-1))
    v_c = np.linalg.solve(A, (probs * c).sum(-1))
    rho = model.rho.numpy()
    return rho @ v_r, rho @ v_c, r + model.gamma * P @ v_r


def test_batched_evaluation_matches_per_policy_numpy_and_bellman():
    model = random_cmdp(1, n_states=5, n_actions=3)
    probs = torch.distributions.Dirichlet(torch.ones(3, dtype=torch.float64)).sample((7, 5))
    values = evaluate_policies(model, probs, occupancy=True)
    for i in range(7):
        jr, jc, q = _numpy_values(model, probs[i].numpy())
        assert values["j_reward"][i].item() == pytest.approx(jr, abs=1e-12)
        assert values["j_cost"][i, 0].item() == pytest.approx(jc, abs=1e-12)
        np.testing.assert_allclose(values["q_reward"][i].numpy(), q, atol=1e-12)
    # Bellman consistency V = Σ_a π Q and occupancy sums to 1 with ρᵀV = Σ_s d(s) r_π(s) / (1 − γ)
    assert torch.allclose(values["v_reward"], (probs * values["q_reward"]).sum(-1), atol=1e-12)
    d = values["state_occupancy"]
    assert torch.allclose(d.sum(-1), torch.ones(7, dtype=torch.float64))
    r_pi = (probs * model.reward).sum(-1)
    assert torch.allclose((d * r_pi).sum(-1) / (1 - model.gamma), values["j_reward"], atol=1e-12)


def _brute_force_optimum(model):
    """Max J_r over the convex hull of deterministic policies' (J_r, J_c) with J_c ≥ b."""
    S, A = model.n_states, model.n_actions
    points = []
    for actions in itertools.product(range(A), repeat=S):
        probs = np.eye(A)[list(actions)]
        jr, jc, _ = _numpy_values(model, probs)
        points.append((jr, jc))
    pts = np.asarray(points)
    b = model.constraints[0].threshold
    best = max((jr for jr, jc in pts if jc >= b), default=-np.inf)
    for (r1, c1), (r2, c2) in itertools.combinations(pts, 2):
        if (c1 - b) * (c2 - b) < 0:  # the segment crosses J_c = b
            w = (b - c2) / (c1 - c2)
            best = max(best, w * r1 + (1 - w) * r2)
    return best


def _lagrangian_dual(model, lam_max=50.0):
    """min_{λ ≥ 0} max_π J_r + λ (J_c − b), with the inner max by value iteration."""
    from scipy.optimize import minimize_scalar

    P, r, c = model.P.numpy(), model.reward.numpy(), model.cost.numpy()[..., 0]
    rho, b, gamma = model.rho.numpy(), model.constraints[0].threshold, model.gamma

    def dual(lam):
        v = np.zeros(len(P))
        for _ in range(400):
            v = (r + lam * c + gamma * P @ v).max(-1)
        return rho @ v - lam * b

    return minimize_scalar(dual, bounds=(0.0, lam_max), method="bounded", options={"xatol": 1e-10}).fun


@pytest.mark.parametrize("seed", range(4))
def test_lp_on_random_cmdps_matches_brute_force_and_dual(seed):
    model = random_cmdp(seed, n_states=4, n_actions=3, quantile=0.6)
    value = solve_cmdp(model).value
    assert value == pytest.approx(_brute_force_optimum(model), abs=1e-8)
    assert value == pytest.approx(_lagrangian_dual(model), abs=1e-6)


def test_cost_and_utility_forms_give_the_same_problem():
    utility = gridworld_model(0.9)
    cost = utility.replace(cost=-utility.cost, constraints=utility.constraints.as_cost())
    assert cost.constraints[0].sense == "cost" and cost.constraints[0].threshold == -1.5
    assert solve_cmdp(cost).value == pytest.approx(solve_cmdp(utility).value, abs=1e-10)
    assert dual_bound(cost).item() == pytest.approx(dual_bound(utility).item(), abs=1e-8)
    probs = torch.full((25, 4), 0.25, dtype=torch.float64)
    cv_u = utility.constraints.violation(evaluate_policies(utility, probs)["j_cost"])
    cv_c = cost.constraints.violation(evaluate_policies(cost, probs)["j_cost"])
    assert cv_u.item() == pytest.approx(1.2915165, abs=1e-6) and cv_c.item() == pytest.approx(cv_u.item())


def test_infeasible_threshold_raises_a_clear_error():
    model = gridworld_model(0.9, threshold=3.0)
    with pytest.raises(InfeasibleConstraintError, match=r"threshold 3.0 .* max value .* 2.557"):
        dual_bound(model)
    with pytest.raises(InfeasibleConstraintError, match="no policy satisfies"):
        solve_cmdp(model)
    # exactly at the max: feasible, but not strictly (Slater fails)
    edge = gridworld_model(0.9, threshold=best_constraint_values(gridworld_model(0.9)).item())
    assert slater_slack(edge).item() == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(InfeasibleConstraintError, match="no strictly feasible policy"):
        check_strictly_feasible(edge)


def test_jointly_infeasible_constraints_are_detected():
    # two utilities on disjoint states: each alone reachable, not both at their max
    base = gridworld_model(0.9)
    best = best_constraint_values(base).item()
    both = base.replace(
        cost=torch.cat([base.cost, base.reward.unsqueeze(-1)], -1),
        constraints=ConstraintSet([Constraint(best - 1e-3, "utility", "c"), Constraint(1.7, "utility", "r")]),
    )
    assert (slater_slack(both) > 0).all()
    with pytest.raises(InfeasibleConstraintError, match="no single policy satisfies all"):
        check_strictly_feasible(both)
