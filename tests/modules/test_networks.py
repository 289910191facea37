"""The neural-network pieces one at a time: loss shapes, GAE over K costs, episode statistics, the Lagrangian
advantage, the PID and optimiser duals, stacked per-seed networks and per-seed gradient clipping."""

import functools
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical
from torchrl.objectives.value.functional import generalized_advantage_estimate

from torchrl_cmdp.constraints import Constraint, ConstraintSet
from torchrl_cmdp.estimators.advantages import ConstrainedGAE
from torchrl_cmdp.estimators.episodes import EpisodeCostWindow, MonteCarloReturns
from torchrl_cmdp.modules import TabularSoftmaxPolicy, make_tabular_actor
from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier, OptimizerRule, PIDLagrangian
from torchrl_cmdp.modules.networks import ProblemLinear, make_actor, make_critic
from torchrl_cmdp.objectives import SMDPOLoss, tabular_surrogate_samples
from torchrl_cmdp.optim.per_seed import clip_grad_norm_per_problem

COSTS = ConstraintSet([Constraint(25.0, "cost", "velocity"), Constraint(10.0, "cost", "effort")])


def _discrete_batch(n=32, seed=0):
    torch.manual_seed(seed)
    actor = make_actor(4, Categorical(3, shape=(n,)), num_cells=[8], activation="tanh", distribution="normal")
    td = TensorDict(observation=torch.randn(n, 4), batch_size=[n])
    with torch.no_grad():
        actor(td)
    td["advantage"] = torch.randn(n)
    return actor, td


def _grad(loss, td):
    out = loss(td)["loss_objective"]
    return out, torch.autograd.grad(out, list(loss.actor_network_params.values(True, True)))


# ------------------------------------------------------------------------------------------------ SMDPOLoss
def test_smdpo_loss_same_for_advantage_with_or_without_trailing_one():
    actor, td = _discrete_batch()
    loss = SMDPOLoss(actor, eta=0.5)
    with torch.no_grad():  # move away from π_t so that the loss and its gradient are not trivially zero
        for p in loss.actor_network_params.values(True, True):
            p.add_(0.1)
    flat, g_flat = _grad(loss, td)
    td["advantage"] = td["advantage"].unsqueeze(-1)
    column, g_column = _grad(loss, td)
    assert flat.item() == pytest.approx(column.item(), abs=1e-7) and flat.abs().item() > 1e-4
    for a, b in zip(g_flat, g_column, strict=True):
        assert torch.allclose(a, b, atol=1e-7)


def test_smdpo_loss_mean_without_weights_sum_with_and_none_per_sample():
    actor, td = _discrete_batch(n=10)
    mean = SMDPOLoss(actor, eta=2.0)
    with torch.no_grad():
        for p in mean.actor_network_params.values(True, True):
            p.mul_(1.5)
    per_sample = SMDPOLoss(actor, eta=2.0, reduction="none")
    per_sample.actor_network_params.data.copy_(mean.actor_network_params.data)
    terms = per_sample(td)["loss_objective"]
    assert terms.shape == (10,)
    assert mean(td)["loss_objective"].item() == pytest.approx(terms.mean().item(), rel=1e-6)
    td["sample_weight"] = torch.full((10,), 0.1)
    total = SMDPOLoss(actor, eta=2.0, reduction="sum")
    total.actor_network_params.data.copy_(mean.actor_network_params.data)
    assert total(td)["loss_objective"].item() == pytest.approx(terms.mean().item(), rel=1e-6)
    # TorchRL's weighted mean: Σ w x / Σ w (not Σ w x / N)
    td["sample_weight"] = torch.arange(1.0, 11.0)
    expected = (td["sample_weight"] * terms).sum() / td["sample_weight"].sum()
    assert mean(td)["loss_objective"].item() == pytest.approx(expected.item(), rel=1e-6)


def test_smdpo_loss_errors_name_the_key_and_the_shape():
    actor, td = _discrete_batch()
    with pytest.raises(KeyError, match="advantage"):
        SMDPOLoss(actor, eta=1.0)(td.exclude("advantage"))
    td["advantage"] = torch.randn(32, 2)
    with pytest.raises(ValueError, match="does not match"):
        SMDPOLoss(actor, eta=1.0)(td)
    with pytest.raises(ValueError, match="reduction"):
        SMDPOLoss(actor, eta=1.0, reduction="max")
    with pytest.raises(ValueError, match="eta"):
        SMDPOLoss(actor, eta=-1.0)


@pytest.mark.parametrize("distribution", ["tanh_normal", "normal"])
@pytest.mark.parametrize("kl_estimator", ["log_ratio", "ratio"])
def test_smdpo_loss_on_continuous_actors_vanishes_at_pi_t_and_its_gradient_is_the_policy_gradient(
    distribution, kl_estimator
):
    torch.manual_seed(1)
    n = 64
    actor = make_actor(
        3, Bounded(-1.0, 1.0, shape=(n, 2)), num_cells=[16], activation="tanh", distribution=distribution
    )
    td = TensorDict(observation=torch.randn(n, 3), batch_size=[n])
    with torch.no_grad():
        actor(td)
    td["advantage"] = torch.randn(n, 1)
    loss = SMDPOLoss(actor, eta=0.7, kl_estimator=kl_estimator)
    value, grads = _grad(loss, td)
    assert value.item() == pytest.approx(0.0, abs=1e-6)  # ℓ = 0 and r = 1 at ω = θ_t
    # at ω = θ_t: the paper's form has gradient mean_i (A_i + 1/η) ∇ log π(a_i|s_i); the ratio estimator's KL
    # term has zero gradient per sample, so its gradient is the plain policy gradient mean_i A_i ∇ log π
    weight = td["advantage"][:, 0] + (1 / 0.7 if kl_estimator == "log_ratio" else 0.0)
    params = list(loss.actor_network_params.values(True, True))
    with loss.actor_network_params.to_module(loss.actor_network):
        log_prob = loss.actor_network.get_dist(td).log_prob(td["action"])
    expected = torch.autograd.grad(-(weight * log_prob).mean(), params)
    for a, b in zip(grads, expected, strict=True):
        assert torch.allclose(a, b, atol=1e-5)


def test_ratio_kl_estimator_has_the_same_gradient_in_the_tabular_expectation_form():
    g = torch.Generator().manual_seed(3)
    logits = torch.randn(2, 5, 3, generator=g, dtype=torch.float64)
    probs = torch.softmax(logits, -1)
    q = torch.randn(2, 5, 3, generator=g, dtype=torch.float64)
    adv = q - (probs * q).sum(-1, keepdim=True)
    samples = tabular_surrogate_samples(probs, adv, torch.full((2, 5), 0.2, dtype=torch.float64))
    grads = []
    for estimator in ("log_ratio", "ratio"):
        policy = TabularSoftmaxPolicy(logits + 0.3 * torch.randn(2, 5, 3, generator=g, dtype=torch.float64))
        policy.logits.data.copy_(logits + 0.3)
        loss = SMDPOLoss(
            make_tabular_actor(policy), eta=torch.tensor([0.5, 2.0]), reduction="sum", kl_estimator=estimator
        )
        (grad,) = torch.autograd.grad(loss(samples)["loss_objective"], policy.logits)
        grads.append(grad)
    # Σ_a π_t (r − 1) = Σ_a π_ω − 1 = 0 in the exact form: the two estimators differ only by a constant
    assert torch.allclose(grads[0], grads[1], atol=1e-12)


# ------------------------------------------------------------------------------------------------ GAE over K
def test_constrained_gae_equals_one_torchrl_gae_call_per_signal():
    torch.manual_seed(2)
    B, T, K = 3, 7, 2
    critic = make_critic(4, 1, "state_value", num_cells=[8], activation="tanh")
    cost_critic = make_critic(4, K, "cost_value", num_cells=[8], activation="tanh")
    done = torch.rand(B, T, 1) < 0.2
    terminated = done & (torch.rand(B, T, 1) < 0.5)
    td = TensorDict(
        observation=torch.randn(B, T, 4),
        next=TensorDict(
            observation=torch.randn(B, T, 4),
            reward=torch.randn(B, T, 1),
            cost=torch.rand(B, T, K),
            done=done,
            terminated=terminated,
            batch_size=[B, T],
        ),
        batch_size=[B, T],
    )
    ConstrainedGAE(critic, cost_critic, gamma=0.9, lmbda=0.8)(td)
    assert td["advantage"].shape == (B, T, 1) and td["cost_advantage"].shape == (B, T, K)
    with torch.no_grad():
        v, nv = critic(td.clone())["state_value"], critic(td["next"].clone())["state_value"]
        cv, ncv = cost_critic(td.clone())["cost_value"], cost_critic(td["next"].clone())["cost_value"]
    adv, target = generalized_advantage_estimate(0.9, 0.8, v, nv, td["next", "reward"], done, terminated)
    assert torch.allclose(td["advantage"], adv, atol=1e-5) and torch.allclose(td["value_target"], target, atol=1e-5)
    for k in range(K):
        adv_k, target_k = generalized_advantage_estimate(
            0.9, 0.8, cv[..., k : k + 1], ncv[..., k : k + 1], td["next", "cost"][..., k : k + 1], done, terminated
        )
        assert torch.allclose(td["cost_advantage"][..., k : k + 1], adv_k, atol=1e-5)
        assert torch.allclose(td["cost_value_target"][..., k : k + 1], target_k, atol=1e-5)


# ------------------------------------------------------------------------------------------------ episodes
def _episodes_batch():
    done = torch.tensor([[[0, 1, 0, 0, 1], [0, 0, 0, 0, 0]]], dtype=torch.bool).unsqueeze(-1)
    nxt = TensorDict(
        reward=torch.ones(1, 2, 5, 1), cost=torch.arange(10.0).reshape(1, 2, 5, 1), done=done, batch_size=[1, 2, 5]
    )
    return TensorDict(next=nxt, batch_size=[1, 2, 5])


def test_monte_carlo_returns_by_hand():
    stats = MonteCarloReturns(gamma=0.5, problem_dims=1)(_episodes_batch())
    # env 0: episodes of steps (0, 1) and (2, 3, 4); env 1 never ends (its cost so far 5+6+7+8+9 = 35)
    assert stats["episodes"].tolist() == [2]
    assert stats["discounted_return"].item() == pytest.approx(((1 + 0.5) + (1 + 0.5 + 0.25)) / 2)
    assert stats["episode_return"].item() == pytest.approx(2.5)
    assert stats["episode_cost"].tolist() == [[(0 + 1 + 2 + 3 + 4) / 2]]
    assert stats["unfinished_cost"].tolist() == [[35.0]]


def test_monte_carlo_returns_fit_a_plain_batch_and_name_a_batch_without_time():
    plain = _episodes_batch()[0]  # [N, T] of one problem: the default problem_dims=0
    assert MonteCarloReturns(gamma=0.5)(plain)["episode_return"].item() == pytest.approx(2.5)
    with pytest.raises(ValueError, match=r"problem_dims=1\) reads a batch \[\*P, \(N,\) T\] .* got batch \[5\]"):
        MonteCarloReturns(gamma=0.5, problem_dims=1)(plain[0])


def test_episode_cost_window_falls_back_to_earlier_batches_then_to_unfinished_costs():
    returns = MonteCarloReturns(gamma=1.0, problem_dims=1)
    window = EpisodeCostWindow((1,), 1, window=3)
    none_ended = _episodes_batch()
    none_ended["next", "done"] = torch.zeros(1, 2, 5, 1, dtype=torch.bool)
    assert window(returns(none_ended)).tolist() == [[(10 + 35) / 2]]  # nothing ever ended: the lower bound
    assert window(returns(_episodes_batch())).tolist() == [[5.0]]
    assert window(returns(none_ended)).tolist() == [[5.0]]  # the window's mean
    state = window.state_dict()
    other = EpisodeCostWindow((1,), 1, window=3)
    other.load_state_dict(state)
    assert other(returns(none_ended)).tolist() == window(returns(none_ended)).tolist()


# ------------------------------------------------------------------------------------------------ A_L
def test_lagrangian_advantage_by_hand_with_rescale_and_key_renames():
    td = TensorDict(
        advantage=torch.tensor([[1.0], [2.0]]),
        cost_advantage=torch.tensor([[1.0, 2.0], [0.0, -1.0]]),
        lagrange_multiplier=torch.tensor([[0.5, 1.0], [0.5, 1.0]]),
        batch_size=[2],
    )
    module = LagrangianAdvantage(COSTS)
    module(td)  # cost form: A_r − Σ λ A_c
    assert td["lagrangian_advantage"].tolist() == [[1 - 0.5 - 2.0], [2 - 0 + 1.0]]
    module = LagrangianAdvantage(COSTS, rescale=True)
    module.set_keys(lagrangian_advantage="mixed")
    assert module.out_keys == ["mixed"] and "mixed" not in module.in_keys
    module(td)
    assert td["mixed"][:, 0].tolist() == pytest.approx([(1 - 0.5 - 2.0) / 2.5, 3.0 / 2.5])
    utility = ConstraintSet([Constraint(1.0, "utility"), Constraint(2.0, "utility")])
    LagrangianAdvantage(utility)(td)  # the paper's utility form: A_r + Σ λ A_c
    assert td["lagrangian_advantage"].tolist() == [[1 + 0.5 + 2.0], [2 + 0 - 1.0]]


def test_lagrangian_advantage_standardises_reward_and_centres_costs_per_problem():
    mult = LagrangeMultiplier(
        COSTS, PIDLagrangian(), 100.0, batch_shape=(2,), initial_multiplier=0.5, dtype=torch.float32
    )
    td = TensorDict(
        advantage=torch.randn(2, 50, 1) * 3 + 1, cost_advantage=torch.randn(2, 50, 2) + 4, batch_size=[2, 50]
    )
    LagrangianAdvantage(COSTS, mult, standardize=True)(td)
    a_r = (td["advantage"] - td["advantage"].mean(1, keepdim=True)) / (td["advantage"].std(1, keepdim=True) + 1e-8)
    a_c = td["cost_advantage"] - td["cost_advantage"].mean(1, keepdim=True)
    assert torch.allclose(td["lagrangian_advantage"], a_r - 0.5 * a_c.sum(-1, keepdim=True), atol=1e-5)


# ------------------------------------------------------------------------------------------------ duals
def test_pid_lagrangian_by_hand():
    rule = PIDLagrangian(k_p=0.1, k_i=0.01, k_d=0.01, d_delay=2, p_ema=0.95, d_ema=0.95)
    lam = LagrangeMultiplier(COSTS, rule, 100.0, initial_multiplier=0.001, dtype=torch.float64)
    integral, P, D, history = 0.001, 0.0, 0.0, [0.0]
    for cost in (30.0, 40.0, 20.0, 26.0):
        delta = cost - 25.0
        integral = max(0.0, integral + 0.01 * delta)
        P = 0.95 * P + 0.05 * delta
        D = 0.95 * D + 0.05 * cost
        derivative = max(0.0, D - history[0])
        history = (history + [D])[-2:]
        expected = max(0.0, 0.1 * P + integral + 0.01 * derivative)
        assert lam.step(torch.tensor([cost, 0.0]))[0].item() == pytest.approx(expected, rel=1e-12)
    assert lam.value[1].item() == 0.0  # 0 cost, budget 10: integral and error stay at 0


def test_optimizer_rule_adam_steps_by_hand_and_resumes_from_its_state_dict():
    make = functools.partial(torch.optim.Adam, lr=0.035)
    lam = LagrangeMultiplier(COSTS, OptimizerRule(make), math.inf, initial_multiplier=0.001, dtype=torch.float64)
    # Adam's first step is lr · g / (|g| + eps) with g = slack = d − Ĉ
    assert lam.step(torch.tensor([30.0, 0.0])).tolist() == pytest.approx([0.001 + 0.035, 0.0])
    lam.step(torch.tensor([30.0, 0.0]))
    copy = LagrangeMultiplier(COSTS, OptimizerRule(make), math.inf, initial_multiplier=0.001, dtype=torch.float64)
    copy.load_state_dict(lam.state_dict())
    for cost in (35.0, 10.0, 28.0):
        assert copy.step(torch.tensor([cost, 12.0])).tolist() == lam.step(torch.tensor([cost, 12.0])).tolist()


def test_dual_rules_reject_bad_hyperparameters():
    with pytest.raises(ValueError, match="k_p"):
        PIDLagrangian(k_p=-0.1)
    with pytest.raises(ValueError, match="d_delay"):
        PIDLagrangian(d_delay=0)


# ------------------------------------------------------------------------------------------------ seeds
def test_stacked_networks_equal_separate_per_seed_networks():
    seeds = [3, 1, 2]
    layer = ProblemLinear(4, 5, [torch.Generator().manual_seed(s) for s in seeds])
    alone = ProblemLinear(4, 5, [torch.Generator().manual_seed(1)])
    assert torch.equal(layer.weight[1], alone.weight[0])  # a seed's parameters do not depend on the batch
    x = torch.randn(3, 2, 6, 4)
    y = layer(x)
    for p in range(3):
        expected = torch.nn.functional.linear(x[p], layer.weight[p].T, layer.bias[p])
        assert torch.allclose(y[p], expected, atol=1e-6)
    vmapped = torch.vmap(lambda w, b, xi: xi @ w + b)(layer.weight, layer.bias, x.reshape(3, -1, 4))
    assert torch.allclose(y.reshape(3, -1, 5), vmapped, atol=1e-6)


def test_gradient_clipping_is_per_seed():
    w = torch.zeros(2, 3, requires_grad=True)
    w.grad = torch.tensor([[3.0, 4.0, 0.0], [0.3, 0.4, 0.0]])  # norms 5 and 0.5
    clip_grad_norm_per_problem([w], 1.0, problem_dims=1)
    assert w.grad[0].norm().item() == pytest.approx(1.0, rel=1e-5)
    assert w.grad[1].tolist() == pytest.approx([0.3, 0.4, 0.0])


def test_tensor_output_module_writes_what_tensordict_module_writes_without_from_any(monkeypatch):
    """docs/neural.md §speed."""
    from tensordict.nn import TensorDictModule

    from torchrl_cmdp.modules import StateIndependentScale, TensorOutputModule

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 2), StateIndependentScale(2))
    td = TensorDict(observation=torch.randn(5, 4), batch_size=[5])
    for inplace in (True, False, "empty"):
        keys = {"in_keys": ["observation"], "out_keys": ["loc", "scale"], "inplace": inplace}
        expected = TensorDictModule(net, **keys)(td.clone())
        with monkeypatch.context() as patched:  # a call of from_any would fail the module
            patched.setattr(TensorDict, "from_any", classmethod(lambda *a, **k: pytest.fail("from_any called")))
            written = TensorOutputModule(net, **keys)(td.clone())
        assert type(written) is type(expected) and set(written.keys()) == set(expected.keys())
        assert written.batch_size == expected.batch_size and (written == expected).all()
    # the actor and critics the recipes build use it, with the same numbers as before
    actor, _ = _discrete_batch()
    assert isinstance(actor.module[0], TensorOutputModule)
    critic = make_critic(4, 2, "cost_value", num_cells=[8], activation="tanh")
    assert isinstance(critic, TensorOutputModule) and critic(td.clone())["cost_value"].shape == (5, 2)


@pytest.mark.parametrize("distribution", ["normal", "tanh_normal"])
def test_init_std_is_the_gaussians_initial_scale(distribution):
    actor = make_actor(
        3, Bounded(-1.0, 1.0, shape=(4, 2)), num_cells=[8], activation="tanh", distribution=distribution, init_std=0.5
    )
    head = actor.module[0].module[-1]  # StateIndependentScale / NormalParamExtractor after the MLP
    _, scale = head(torch.zeros(4, 2 if distribution == "normal" else 4))
    assert torch.allclose(scale, torch.full((4, 2), 0.5))  # σ = init_std at a zero network output
    with pytest.raises(ValueError, match=r"network.init_std must be in \(0.0, inf\), got \[0.0\]"):
        make_actor(
            3, Bounded(-1.0, 1.0, shape=(2,)), num_cells=[8], activation="tanh", distribution="normal", init_std=0
        )


def test_the_cost_advantage_standardised_for_cups_projection():
    """``standardize_costs``: each centred ``A_{c,k}`` divided by its per-seed standard deviation (unit variance per
    seed and column); ``terms`` picks the reward alone or the costs alone (docs/algorithms.md §CUP)."""
    from torchrl_cmdp.constraints import Constraint, ConstraintSet

    costs = ConstraintSet([Constraint(1.0, "cost"), Constraint(2.0, "cost")])
    g = torch.Generator().manual_seed(0)
    td = TensorDict(
        advantage=torch.randn(2, 50, 1, generator=g), cost_advantage=3.0 * torch.randn(2, 50, 2, generator=g) + 1.0,
        lagrange_multiplier=torch.tensor([[0.5, 2.0], [1.0, 0.0]]), batch_size=[2],
    )  # fmt: skip
    mix = LagrangianAdvantage(costs, standardize=True, standardize_costs=True, terms="costs")
    out = mix(td.clone())["lagrangian_advantage"].squeeze(-1)
    centred = td["cost_advantage"] - td["cost_advantage"].mean(1, keepdim=True)
    unit = centred / (centred.std(1, keepdim=True) + 1e-8)
    expected = -(td["lagrange_multiplier"].unsqueeze(1) * unit).sum(-1)  # σ = −1 for a cost
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-6)
    reward = LagrangianAdvantage(costs, standardize=True, terms="reward")(td.clone())["lagrangian_advantage"]
    a = td["advantage"]
    torch.testing.assert_close(reward, (a - a.mean(1, keepdim=True)) / (a.std(1, keepdim=True) + 1e-8))
