"""The optimisers of torchrl_cmdp.optim: coin betting by hand and against parameterfree, the natural-gradient step
against an explicit Fisher solve."""

import functools
import logging

import parameterfree
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Categorical
from torchrl.modules import ProbabilisticActor

from torchrl_cmdp.constraints import Constraint, ConstraintSet
from torchrl_cmdp.modules.multipliers import COCOB as COCOBRule
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier, OptimizerRule
from torchrl_cmdp.modules.networks import make_actor
from torchrl_cmdp.objectives import LagrangianPGLoss
from torchrl_cmdp.optim import COCOB, KT, NaturalGradient, TrustRegionProblem

GRADIENTS = ([1.0, -2.0], [-0.5, 1.0], [0.25, 0.5])


def _run(optimizer_class, start, gradients, **kwargs):
    x = torch.tensor(start, dtype=torch.float64, requires_grad=True)
    optimizer = optimizer_class([x], **kwargs)
    path = []
    for g in gradients:
        x.grad = torch.tensor(g, dtype=torch.float64)
        optimizer.step()
        path.append(x.detach().clone())
    return path, optimizer


def test_kt_faithful_three_steps_by_hand():
    # outcome o = -g; bet = x; o <- max(o, 0) where bet <= 0; S += o; W += o * bet; x = S * W / t
    path, _ = _run(KT, [1.0, 1.0], ([-1.0, 0.5], [0.5, -2.0], [-0.25, 1.0]))
    # t=1: S=[1,-.5], W=[2,.5], x=[2,-.25];  t=2: coordinate 2 bets -.25 (o=2 kept), S=[.5,1.5], W=[1,0], x=[.25,0]
    # t=3: coordinate 2 bets 0 so o=-1 -> 0: S=[.75,1.5], W=[1.0625,0], x=[.75*1.0625/3, 0]
    expected = [[2.0, -0.25], [0.25, 0.0], [0.265625, 0.0]]
    for x, e in zip(path, expected, strict=True):
        assert x.tolist() == pytest.approx(e, abs=1e-15)


def test_kt_textbook_is_parameterfree_kt_on_one_coordinate():
    gradients = [[0.3], [-0.7], [0.2], [0.9], [-0.1]]
    ours, _ = _run(KT, [0.5], gradients, initial_wealth=1e-4, faithful=False)
    theirs, _ = _run(parameterfree.KT, [0.5], gradients, w=1e-4)
    for a, b in zip(ours, theirs, strict=True):
        assert a.item() == pytest.approx(b.item(), abs=1e-15)
    # by hand: t=1 bets 0 (W stays 1e-4), x = x0 + (-0.3) * 1e-4 / 2
    assert ours[0].item() == pytest.approx(0.5 - 0.3e-4 / 2, abs=1e-15)


def test_cocob_three_steps_by_hand():
    path, optimizer = _run(COCOB, [0.0, 1.0], GRADIENTS, alpha=2.0, eps=0.0)
    # t=1: L=[1,2], G=[1,2], θ=[-1,2], R=0, den=[1·max(2,2), 2·max(4,4)] -> x = [-1/2, 1 + 2·2/8]
    # t=2: θ=[-.5,1], R=0 (the wager lost), den=[2.5, 10] -> x = [-.5/2.5, 1 + 1·2/10]
    # t=3: coordinate 1's R = .25·.2 = .05: x = -.75·1.05/2.75; coordinate 2: x = 1 + .5·2/11
    expected = [[-0.5, 1.5], [-0.2, 1.2], [-0.75 * 1.05 / 2.75, 1.0 + 1.0 / 11.0]]
    for x, e in zip(path, expected, strict=True):
        assert x.tolist() == pytest.approx(e, abs=1e-15)
    assert optimizer.state_dict()["state"][0]["reward"].tolist() == pytest.approx([0.05, 0.0], abs=1e-15)


def test_cocob_equals_parameterfree_cocob():
    g = torch.Generator().manual_seed(0)
    start = torch.randn(5, generator=g, dtype=torch.float64).tolist()
    gradients = [torch.randn(5, generator=g, dtype=torch.float64).tolist() for _ in range(30)]
    ours, _ = _run(COCOB, start, gradients, alpha=100.0, eps=1e-8)
    theirs, _ = _run(parameterfree.COCOB, start, gradients, alpha=100.0, eps=1e-8)
    for a, b in zip(ours, theirs, strict=True):
        assert torch.allclose(a, b, atol=1e-12, rtol=0)


def test_coin_betting_state_dict_round_trips_exactly():
    for optimizer_class in (KT, COCOB):
        _, first = _run(optimizer_class, [0.3, -0.2], GRADIENTS[:2])
        x = first.param_groups[0]["params"][0]
        y = x.detach().clone().requires_grad_(True)
        second = optimizer_class([y])
        second.load_state_dict(first.state_dict())
        for p, opt in ((x, first), (y, second)):
            p.grad = torch.tensor(GRADIENTS[2], dtype=torch.float64)
            opt.step()
        assert torch.equal(x, y)


def test_cocob_skips_non_finite_coordinates():
    path, optimizer = _run(COCOB, [0.0, 1.0], ([1.0, float("nan")], [-0.5, float("inf")]), alpha=2.0, eps=0.0)
    assert path[-1][1].item() == 1.0 and path[-1][0].item() == pytest.approx(-0.2)
    assert optimizer.skipped == 2 and torch.isfinite(path[-1]).all()


def test_cocob_optimizer_on_lambda_is_the_cbp_dual_rule():
    constraints = ConstraintSet([Constraint(1.0, "cost"), Constraint(2.0, "cost")])
    slacks = torch.tensor([[[0.5, -1.0]], [[2.0, 0.25]], [[-0.75, 1.5]], [[0.1, -0.2]]], dtype=torch.float64)
    for faithful in (True, False):
        rule = LagrangeMultiplier(constraints, COCOBRule(50.0, faithful=faithful), 10.0, (1,), initial_multiplier=1.0)
        optimizer = functools.partial(COCOB, alpha=50.0, eps=0.0, faithful=faithful)
        as_optimizer = LagrangeMultiplier(constraints, OptimizerRule(optimizer), 10.0, (1,), initial_multiplier=1.0)
        for slack in slacks:
            values = constraints.as_cost().thresholds(slack) + slack  # J_c whose slack is `slack`
            assert torch.allclose(rule.step(values), as_optimizer.step(values), atol=1e-14, rtol=0)


def test_coin_betting_rejects_bad_hyperparameters():
    x = [torch.zeros(2, requires_grad=True)]
    with pytest.raises(ValueError, match="COCOB alpha"):
        COCOB(x, alpha=-1.0)
    with pytest.raises(ValueError, match="KT initial_wealth"):
        KT(x, initial_wealth=0.0)


# ------------------------------------------------------------------------------------------------ natural gradient
def _categorical_actor(seeds=None):
    """A 3-action softmax policy, linear in a 2-dim observation (8 parameters; or one per seed, stacked)."""
    if seeds is None:
        torch.manual_seed(3)
        net = torch.nn.Linear(2, 3, dtype=torch.float64)
        module = TensorDictModule(net, in_keys=["observation"], out_keys=["logits"])
        return ProbabilisticActor(
            module,
            in_keys=["logits"],
            spec=Categorical(3),
            distribution_class=torch.distributions.Categorical,
            return_log_prob=True,
        )
    return make_actor(2, Categorical(3), num_cells=[], activation="tanh", distribution="normal", seeds=seeds).double()


def _samples(actor, batch):
    g = torch.Generator().manual_seed(7)
    obs = torch.randn(*batch, 2, generator=g, dtype=torch.float64)
    with torch.no_grad():
        data = actor(TensorDict(observation=obs, batch_size=batch))
    data.set("advantage", torch.randn(*batch, generator=g, dtype=torch.float64))
    return data


def _closures(loss, data):
    with torch.no_grad():
        reference = loss.distribution(data)
    return (lambda: -loss(data)["surrogate"]), (lambda: loss.kl(data, reference))


def test_natural_gradient_direction_is_the_exact_fisher_solve():
    actor = _categorical_actor()
    data = _samples(actor, (64,))
    loss = LagrangianPGLoss(actor)
    loss_fn, kl_fn = _closures(loss, data)
    params = list(actor.parameters())
    optimizer = NaturalGradient(params, damping=0.1, cg_iters=50)
    x, xFx, _ = optimizer.direction(loss_fn, kl_fn)
    flat_x = torch.cat([v.flatten() for v in x])

    # the explicit Fisher of a linear softmax policy, z = W s + b: F = mean_i J_iᵀ (diag π_i − π_i π_iᵀ) J_i with
    # J_i = ∂z/∂(W, b) = [I ⊗ s_iᵀ, I]; the gradient of −mean(r A) at θ_old: −mean_i A_i J_iᵀ (e_{a_i} − π_i)
    obs, actions, adv = data["observation"], data["action"], data["advantage"]
    probs = torch.softmax(actor.module[0].module(obs), -1).detach()
    eye = torch.eye(3, dtype=torch.float64)
    jac = torch.stack([torch.cat([torch.kron(eye, o.unsqueeze(0)), eye], 1) for o in obs])  # [N, 3, 9]
    curvature = torch.diag_embed(probs) - probs.unsqueeze(-1) * probs.unsqueeze(-2)
    fisher = (jac.transpose(1, 2) @ curvature @ jac).mean(0)
    score = torch.nn.functional.one_hot(actions, 3).double() - probs
    gradient = -(adv.unsqueeze(-1) * (jac.transpose(1, 2) @ score.unsqueeze(-1)).squeeze(-1)).mean(0)
    theta0 = torch.cat([p.detach().flatten() for p in params])
    exact = torch.linalg.solve(fisher + 0.1 * torch.eye(len(theta0), dtype=theta0.dtype), -gradient)
    assert torch.allclose(flat_x, exact, atol=1e-6, rtol=0)
    assert xFx.item() == pytest.approx((exact @ (fisher + 0.1 * torch.eye(len(theta0))) @ exact).item(), rel=1e-6)

    # the step: within the trust region, and the surrogate improved
    before = loss_fn().item()
    result = NaturalGradient(params, max_kl=0.01).step(TrustRegionProblem(loss_fn, kl_fn))
    assert bool(result["accepted"]) and kl_fn().item() <= 0.01 + 1e-12
    assert loss_fn().item() < before


def test_natural_gradient_per_problem_equals_each_problem_alone():
    seeds = [1, 2, 3]
    actor = _categorical_actor(seeds)
    data = _samples(actor, (3, 40))
    loss = LagrangianPGLoss(actor, problem_dims=1)
    result = NaturalGradient(list(actor.parameters()), problem_dims=1).step(TrustRegionProblem(*_closures(loss, data)))
    assert result["accepted"].shape == (3,)
    for i, seed in enumerate(seeds):
        alone = _categorical_actor([seed])
        alone_data = data[i : i + 1]
        alone_loss = LagrangianPGLoss(alone, problem_dims=1)
        NaturalGradient(list(alone.parameters()), problem_dims=1).step(
            TrustRegionProblem(*_closures(alone_loss, alone_data))
        )
        for batched, single in zip(actor.parameters(), alone.parameters(), strict=True):
            assert torch.allclose(batched[i], single[0], atol=1e-10, rtol=0)


def test_natural_gradient_rejects_a_step_the_line_search_cannot_accept(caplog):
    actor = _categorical_actor()
    data = _samples(actor, (32,))
    loss = LagrangianPGLoss(actor)
    loss_fn, kl_fn = _closures(loss, data)
    before = [p.detach().clone() for p in actor.parameters()]
    optimizer = NaturalGradient(list(actor.parameters()), max_kl=0.01)
    with caplog.at_level(logging.INFO, logger="torchrl_cmdp.optim.natural_gradient"):
        result = optimizer.step(TrustRegionProblem(loss_fn, lambda: kl_fn() + 1.0))  # every trial reports KL > δ
    assert not bool(result["accepted"]) and result["step_fraction"].item() == 0.0
    assert optimizer.rejected == 1 and "no step" in caplog.text
    assert all(torch.equal(a, b) for a, b in zip(before, actor.parameters(), strict=True))


def test_natural_gradient_rejects_bad_hyperparameters():
    x = [torch.zeros(2, requires_grad=True)]
    with pytest.raises(ValueError, match="damping"):
        NaturalGradient(x, damping=-0.1)
    with pytest.raises(ValueError, match="max_kl"):
        NaturalGradient(x, max_kl=0.0)
    with pytest.raises(ValueError, match="backtrack_coeff"):
        NaturalGradient(x, backtrack_coeff=1.5)


# ------------------------------------------------------------------------------------------------ tabular forms
def _tabular(seed=0, B=3, S=4, A=3):
    g = torch.Generator().manual_seed(seed)
    probs = torch.softmax(torch.randn(B, S, A, generator=g, dtype=torch.float64), -1)
    qs = [torch.randn(B, S, A, generator=g, dtype=torch.float64) for _ in range(6)]
    return probs, qs


def test_npg_tabular_step_is_one_sgd_step_on_the_linear_surrogate():
    from torchrl_cmdp.modules import TabularSoftmaxPolicy, npg_step
    from torchrl_cmdp.updates import NPGPolicyUpdate

    probs, qs = _tabular()
    lr = torch.tensor([0.1, 1.0, 5.0], dtype=torch.float64)
    policy = TabularSoftmaxPolicy(probs.log())
    update = NPGPolicyUpdate(policy, lr)
    expected = probs.log()
    for q in qs:
        update(TensorDict(q_value=q, batch_size=[3]))
        expected = npg_step(expected, q, lr)  # the reference code's π' ∝ π exp(α Q), in log space
        assert torch.equal(policy.logits.detach(), expected)  # bit for bit
    # and by hand: θ ← θ + α Q is π ∝ π exp(α Q)
    theta = probs.log() + lr.view(3, 1, 1) * qs[0]
    direct = probs * torch.exp(lr.view(3, 1, 1) * qs[0])
    assert torch.allclose(torch.softmax(theta, -1), direct / direct.sum(-1, keepdim=True), atol=1e-14)


def test_kt_policy_update_is_the_kt_optimizer_on_the_reference_bets():
    from torchrl_cmdp.modules import TabularSoftmaxPolicy
    from torchrl_cmdp.updates import KTPolicyUpdate

    probs, qs = _tabular(1)
    policy = TabularSoftmaxPolicy(probs.log())
    update = KTPolicyUpdate(policy, gradient_bound=2.0)
    initial = policy.probs()
    sum_g, wealth, bet, current = torch.zeros_like(probs), torch.ones_like(probs), torch.ones_like(probs), initial
    for t, q in enumerate(qs, start=1):
        update(TensorDict(probs=current, q_value=q, batch_size=[3]))
        # the reference code's KT step, by hand: centred outcomes, truncated where w <= 0, w = sum_g * W / t
        g_tilde = q / 2.0 - (q / 2.0 * current).sum(-1, keepdim=True)
        g_tilde = torch.where(bet <= 0, g_tilde.clamp_min(0.0), g_tilde)
        sum_g, wealth = sum_g + g_tilde, wealth + g_tilde * bet
        bet = sum_g * wealth / t
        p_hat = initial * bet.clamp_min(0.0)
        current = torch.where(p_hat.sum(-1, keepdim=True) > 0, p_hat / p_hat.sum(-1, keepdim=True), initial)
        assert torch.equal(update.bet.detach(), bet) and torch.equal(update.wealth, wealth)
        assert torch.allclose(policy.probs(), current, atol=1e-15, rtol=0)
        current = policy.probs()


def test_the_dual_loss_gradient_is_the_slack_and_sgd_on_it_is_projected_gradient_descent():
    from torchrl_cmdp.modules.multipliers import ProjectedGradientDescent
    from torchrl_cmdp.objectives import LagrangeDualLoss

    constraints = ConstraintSet([Constraint(25.0, "cost"), Constraint(2.0, "utility")])
    values = torch.tensor([[30.0, 1.0], [20.0, 3.5]], dtype=torch.float64)
    slack = constraints.slack(values)  # cost: d − Ĉ; utility: J − b
    assert slack.tolist() == [[-5.0, -1.0], [5.0, 1.5]]
    lam = torch.tensor([[0.5, 1.0], [2.0, 0.0]], dtype=torch.float64, requires_grad=True)
    out = LagrangeDualLoss()(TensorDict(lagrange_multiplier=lam, slack=slack, batch_size=[]))
    assert out["loss_multiplier"].item() == pytest.approx(0.5 * -5 + 1.0 * -1 + 2.0 * 5 + 0.0)  # −λ(Ĉ − d) summed
    out["loss_multiplier"].backward()
    assert torch.equal(lam.grad, slack)
    gradient_rule = LagrangeMultiplier(constraints, ProjectedGradientDescent(0.1), 100.0, (2,), initial_multiplier=1.0)
    sgd_rule = LagrangeMultiplier(
        constraints, OptimizerRule(functools.partial(torch.optim.SGD, lr=0.1)), 100.0, (2,), initial_multiplier=1.0
    )
    for _ in range(3):
        assert torch.allclose(gradient_rule.step(values), sgd_rule.step(values), atol=1e-15, rtol=0)


def test_natural_gradient_names_a_closure_that_reuses_a_freed_graph():
    from torchrl_cmdp.optim import NaturalGradient

    w = torch.nn.Parameter(torch.tensor([1.0, -2.0]))
    once = (w**2).sum()  # computed once: the second evaluation back-propagates through a freed graph
    optimizer = NaturalGradient([w], max_kl=0.01)
    with pytest.raises(ValueError, match=r"each call must build a new graph .* loss.trust_region_problem\(batch\)"):
        optimizer.step(TrustRegionProblem(lambda: once, lambda: once))
