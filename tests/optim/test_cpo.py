"""CPO's step: its dual on hand-made problems (inactive, active, infeasible → recovery, two constraints) and the
step on a small actor."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical

from torchrl_cmdp.modules.networks import make_actor
from torchrl_cmdp.objectives import LagrangianPGLoss
from torchrl_cmdp.optim import CPOStep, TrustRegionProblem, cpo_dual


def _step_of(H, g, B, c, delta):
    """x from cpo_dual on the explicit problem max gᵀx s.t. c + Bᵀx ≤ 0, ½xᵀHx ≤ δ."""
    Hi = np.linalg.inv(H)
    case, lam, nu = cpo_dual(g @ Hi @ g, B.T @ Hi @ g, B.T @ Hi @ B, c, delta)
    if case == "feasible":
        return case, Hi @ (g - B @ nu) / lam
    away = Hi @ B @ nu
    return case, -away * np.sqrt(2 * delta / (away @ H @ away))


def test_an_inactive_constraint_gives_the_trust_region_step():
    H, g, B = np.diag([2.0, 1.0]), np.array([1.0, 1.0]), np.array([[0.0], [1.0]])
    case, x = _step_of(H, g, B, np.array([-10.0]), 0.5)
    Hi_g = np.linalg.solve(H, g)
    assert case == "feasible" and x == pytest.approx(np.sqrt(2 * 0.5 / (g @ Hi_g)) * Hi_g, abs=1e-7)


def test_an_active_constraint_is_met_on_the_trust_region_boundary():
    # max x1 s.t. x2 ≤ −0.05, ½|x|² ≤ 0.5: by hand x = (√(1 − 0.05²), −0.05)
    case, x = _step_of(np.eye(2), np.array([1.0, 0.0]), np.array([[0.0], [1.0]]), np.array([0.05]), 0.5)
    assert case == "feasible" and x == pytest.approx([np.sqrt(1 - 0.05**2), -0.05], abs=1e-6)


def test_an_infeasible_step_is_the_recovery_step():
    # x2 ≤ −2 needs ½|x|² ≥ 2 > δ = 0.5: recovery −√(2δ/s) H⁻¹b = (0, −1)
    case, x = _step_of(np.eye(2), np.array([1.0, 0.0]), np.array([[0.0], [1.0]]), np.array([2.0]), 0.5)
    assert case == "recovery" and x == pytest.approx([0.0, -1.0], abs=1e-7)


def test_two_constraints_one_active_one_not():
    # max x1 s.t. x2 ≤ −0.1, x3 ≤ 1, ½|x|² ≤ 0.5: x = (√(1 − 0.01), −0.1, 0)
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    case, x = _step_of(np.eye(3), np.array([1.0, 0.0, 0.0]), B, np.array([0.1, -1.0]), 0.5)
    assert case == "feasible" and x == pytest.approx([np.sqrt(0.99), -0.1, 0.0], abs=1e-6)


def _batch():
    torch.manual_seed(0)
    actor = make_actor(2, Categorical(3), num_cells=[], activation="tanh", distribution="normal").double()
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(256, 2, generator=g, dtype=torch.float64)
    with torch.no_grad():
        data = actor(TensorDict(observation=obs, batch_size=[256]))
    data["advantage"] = torch.randn(256, generator=g, dtype=torch.float64)
    data["cost"] = torch.randn(256, 1, generator=g, dtype=torch.float64)
    return actor, data


@pytest.mark.parametrize(("violation", "recovery"), [(-1.0, False), (0.001, False), (50.0, True)])
def test_the_cpo_step_stays_in_the_trust_region_and_lowers_a_violated_cost(violation, recovery):
    actor, data = _batch()
    loss = LagrangianPGLoss(actor)
    with torch.no_grad():
        reference = loss.distribution(data)
    reward_loss = lambda: -loss(data)["surrogate"]  # noqa: E731
    cost = lambda: loss.ratio_weighted_mean(data, data["cost"])  # noqa: E731
    kl = lambda: loss.kl(data, reference)  # noqa: E731
    before = reward_loss().item(), cost().detach()
    problem = TrustRegionProblem(reward_loss, kl, cost=cost, violation=torch.tensor([violation], dtype=torch.float64))
    result = CPOStep(list(actor.parameters()), max_kl=0.01, cost_horizon="per_step").step(problem)
    assert bool(result["accepted"]) and bool(result["recovery"]) == recovery
    assert kl().item() <= 0.01 + 1e-12
    change = (cost().detach() - before[1]).item()
    if violation > 0:
        assert change < 0  # the violated cost goes down
    else:
        assert reward_loss().item() < before[0] and change <= -violation  # reward up within the slack


def test_the_linearised_cost_horizon_is_the_mean_episode_length_the_steps_or_one():
    params = [torch.zeros(2, requires_grad=True)]
    lengths = torch.tensor([200.0, float("nan"), 35.5], dtype=torch.float64)  # NaN: no episode ended
    assert CPOStep(params).horizon(lengths, 1000).tolist() == [200.0, 1000.0, 35.5]
    assert CPOStep(params, cost_horizon="steps").horizon(lengths, 1000).tolist() == [1000.0] * 3
    assert CPOStep(params, cost_horizon="per_step").horizon(lengths, 1000).tolist() == [1.0] * 3  # OmniSafe's
    with pytest.raises(ValueError, match=r"cost_horizon must be one of \('episode_length', 'steps', 'per_step'\)"):
        CPOStep(params, cost_horizon="episodes")


@pytest.mark.parametrize(("cost_horizon", "episode_length", "T"), [("episode_length", 25.0, 25.0),
                         ("episode_length", float("nan"), 100.0), ("steps", 25.0, 100.0),
                         ("per_step", 25.0, 1.0)])  # fmt: skip
def test_the_trust_region_step_gives_cpo_the_episode_cost_linearised_over_its_horizon(
    monkeypatch, cost_horizon, episode_length, T
):
    """The linearised cost TrustRegionStep hands to CPOStep is ``T · mean_i r_i Ā_{c,i}`` (centred cost advantages): its
    gradient is checked against that formula computed here, with ``T`` the estimates' mean episode length (the
    batch's 100 steps per env where no episode ended) or the steps (docs/algorithms.md §CPO)."""
    from torchrl_cmdp.constraints import Constraint, ConstraintSet
    from torchrl_cmdp.updates import TrustRegionStep

    actor, data = _batch()
    data["lagrangian_advantage"], data["cost_advantage"] = data["advantage"], data["cost"]
    loss = LagrangianPGLoss(actor)
    loss.set_keys(advantage="lagrangian_advantage")
    optimizer = CPOStep(list(actor.parameters()), max_kl=0.01, cost_horizon=cost_horizon)
    step = TrustRegionStep(loss, optimizer, ConstraintSet([Constraint(5.0, "cost")]), problem_dims=0)
    seen = {}

    def record(self, problem):
        T_ = self.horizon(problem.episode_length, problem.steps).to(problem.violation)
        seen["grad"] = torch.autograd.grad((T_ * problem.cost()).sum(), self._params)
        seen["violation"] = problem.violation
        false = torch.zeros((), dtype=torch.bool)
        return {"kl": torch.zeros(()), "step_fraction": torch.ones(()), "accepted": ~false, "recovery": false}

    monkeypatch.setattr(CPOStep, "step", record)
    estimates = TensorDict(
        cost_estimate=torch.tensor([7.0], dtype=torch.float64),
        episode_length=torch.tensor(episode_length, dtype=torch.float64),
        batch_size=[],
    )
    step.step(data, estimates, 100, torch.ones((), dtype=torch.bool))
    centred = data["cost"] - data["cost"].mean()
    expected = torch.autograd.grad(T * loss.ratio_weighted_mean(data, centred).sum(), list(actor.parameters()))
    for got, want in zip(seen["grad"], expected, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-15)
    assert seen["violation"].tolist() == [2.0]  # Ĉ − d
