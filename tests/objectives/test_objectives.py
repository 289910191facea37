import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_cmdp.modules import TabularSoftmaxPolicy, make_tabular_actor
from torchrl_cmdp.objectives import SMDPOLoss, tabular_surrogate_samples
from torchrl_cmdp.updates import KTPolicyUpdate, NPGPolicyUpdate, SMDPOPolicyUpdate, TabularSMDPOUpdate

B, S, A = 3, 6, 4


def _problem(seed=0):
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(B, S, A, generator=g, dtype=torch.float64)
    probs = torch.softmax(logits, -1)
    q = torch.randn(B, S, A, generator=g, dtype=torch.float64)
    adv = q - (probs * q).sum(-1, keepdim=True)
    weight = torch.rand(B, S, generator=g, dtype=torch.float64)
    return logits, probs, q, adv, weight


def _td(probs, q, adv, weight):
    return TensorDict(probs=probs, q_value=q, advantage=adv, state_weight=weight, batch_size=[B])


def test_smdpo_closed_form_gradient_equals_autograd_of_the_loss():
    logits, probs, q, adv, weight = _problem()
    eta = torch.tensor([0.5, 1.0, 10.0], dtype=torch.float64)
    lr = torch.tensor([0.1, 1.0, 0.3], dtype=torch.float64)
    fast, slow = TabularSoftmaxPolicy(logits), TabularSoftmaxPolicy(logits)
    TabularSMDPOUpdate(fast, eta, lr, inner_steps=7)(_td(probs, q, adv, weight))
    loss = SMDPOLoss(make_tabular_actor(slow), eta, reduction="sum")
    SMDPOPolicyUpdate(loss, lr, inner_steps=7)(tabular_surrogate_samples(probs, adv, weight))
    assert torch.allclose(fast.probs(), slow.probs(), atol=1e-12)


def test_smdpo_loss_vanishes_at_the_current_policy_and_its_gradient_is_w_pi_A():
    logits, probs, _, adv, weight = _problem(1)
    policy = TabularSoftmaxPolicy(logits)
    loss = SMDPOLoss(make_tabular_actor(policy), eta=2.0, reduction="sum")
    out = loss(tabular_surrogate_samples(probs, adv, weight))
    assert out["loss_objective"].item() == pytest.approx(0.0, abs=1e-12)
    assert out["surrogate"].shape == (B,) or out["surrogate"].shape == ()
    (grad,) = torch.autograd.grad(out["loss_objective"], policy.logits)
    assert torch.allclose(-grad, weight.unsqueeze(-1) * probs * adv, atol=1e-12)


def test_smdpo_many_inner_steps_reach_the_closed_form():
    logits, probs, _, adv, _ = _problem(2)
    eta = 0.3
    assert (1 + eta * adv > 0).all()  # interior case: π ∝ π_t (1 + η A) exactly
    policy = TabularSoftmaxPolicy(logits)
    td = _td(probs, adv, adv, torch.ones(B, S, dtype=torch.float64))
    TabularSMDPOUpdate(policy, eta=eta, lr=1.0, inner_steps=3000)(td)
    target = probs * (1 + eta * adv).clamp_min(0)
    target = target / target.sum(-1, keepdim=True)
    assert torch.allclose(policy.probs(), target, atol=1e-9)


def test_smdpo_where_one_plus_eta_a_is_negative_the_surrogate_pushes_that_action_to_zero():
    # Where 1 + ηA < 0 the weight of log π_ω(a) is negative: the surrogate is unbounded and no inner loop
    # converges to π_t·max(1 + ηA, 0); that action's probability goes to 0 (documented in TabularSMDPOUpdate).
    probs = torch.tensor([[[0.4, 0.3, 0.2, 0.1]]], dtype=torch.float64)
    q = torch.tensor([[[1.0, 0.5, -1.0, 0.2]]], dtype=torch.float64)
    adv = q - (probs * q).sum(-1, keepdim=True)
    assert (1 + 3.0 * adv)[0, 0, 2] < 0
    policy = TabularSoftmaxPolicy.from_probs(probs)
    td = TensorDict(probs=probs, advantage=adv, state_weight=torch.ones(1, 1, dtype=torch.float64), batch_size=[1])
    TabularSMDPOUpdate(policy, eta=3.0, lr=1.0, inner_steps=1000)(td)
    assert policy.probs()[0, 0, 2] < 1e-100


@pytest.mark.parametrize("kl_estimator", ["ratio", "log_ratio"])
def test_smdpo_clip_epsilon_stops_the_unbounded_push_and_pulls_back_from_outside(kl_estimator):
    # One state, samples of 4 actions at known ratios r = π_ω/π_t; η = 0.5, ε = 0.2 (r ∈ [0.8, 1.2]).
    # a0: r = 1 inside, A = 1: its term is the unclipped one. a1: r = 0.7 < 0.8 with 1 + ηA = −1 < 0: lowering r
    # raises f, the clipped term is constant, no gradient. a2: r = 1.5 > 1.2 with A = −1: under "ratio" f is past
    # its maximum r* = 1 + ηA = 0.5 and falls, the unclipped term pulls back; under "log_ratio" f = (A + 1/η)ℓ still
    # rises, constant. a3: r = 1.5 with A = 2 (f rises in both forms): constant, no gradient.
    eta, eps = 0.5, 0.2
    current = torch.tensor([0.4, 0.14, 0.3, 0.16], dtype=torch.float64)
    ratio = torch.tensor([1.0, 0.7, 1.5, 1.5], dtype=torch.float64)
    behaviour = current / ratio
    adv = torch.tensor([1.0, -4.0, -1.0, 2.0], dtype=torch.float64)
    policy = TabularSoftmaxPolicy(current.log().view(1, 1, 4))
    loss = SMDPOLoss(make_tabular_actor(policy), eta, reduction="sum", kl_estimator=kl_estimator, clip_epsilon=eps)
    samples = TensorDict(
        observation=torch.zeros(1, 4, dtype=torch.long),
        action=torch.arange(4).view(1, 4),
        sample_weight=torch.ones(1, 4, dtype=torch.float64),
        advantage=adv.view(1, 4),
        action_log_prob=behaviour.log().view(1, 4),
        batch_size=[1, 4],
    )
    (grad,) = torch.autograd.grad(loss(samples)["loss_objective"], policy.logits)
    # f'(ℓ) = A + 1/η − r/η (ratio) or A + 1/η (log_ratio); dℓ_a/dθ = e_a − π_ω
    slope = adv + 1 / eta - (ratio / eta if kl_estimator == "ratio" else 0.0)
    pulls_back = 1.0 if kl_estimator == "ratio" else 0.0
    active = torch.tensor([1.0, 0.0, pulls_back, 0.0], dtype=torch.float64)
    expected = -sum(active[a] * slope[a] * (torch.eye(4, dtype=torch.float64)[a] - current) for a in range(4))
    assert torch.allclose(grad.view(4), expected, atol=1e-12)
    # the bound is a buffer (as TorchRL's ClipPPOLoss's): annealed in place to ε = 0.6, r = 0.7 and 1.5 are inside
    # [0.4, 1.6] and every sample pulls, as a loss built with 0.6
    loss.clip_epsilon.fill_(0.6)
    wide = SMDPOLoss(make_tabular_actor(policy), eta, reduction="sum", kl_estimator=kl_estimator, clip_epsilon=0.6)
    (annealed,) = torch.autograd.grad(loss(samples)["loss_objective"], policy.logits)
    (built,) = torch.autograd.grad(wide(samples)["loss_objective"], policy.logits)
    assert torch.equal(annealed, built) and not torch.equal(annealed, grad)
    with pytest.raises(ValueError, match="clip_epsilon must be in \\(0, 1\\)"):
        SMDPOLoss(make_tabular_actor(policy), eta, clip_epsilon=1.5)


def test_gda_is_the_multiplicative_npg_update_exactly():
    logits, probs, q, adv, weight = _problem(4)
    policy = TabularSoftmaxPolicy(logits)
    lr = torch.tensor([0.1, 1.0, 5.0], dtype=torch.float64)
    NPGPolicyUpdate(policy, lr)(_td(probs, q, adv, weight))
    expected = probs.numpy() * np.exp(lr.numpy()[:, None, None] * q.numpy())
    expected /= expected.sum(-1, keepdims=True)
    np.testing.assert_allclose(policy.probs().numpy(), expected, atol=1e-14)
    assert torch.allclose(torch.logsumexp(policy.logits, -1), torch.zeros(B, S, dtype=torch.float64))  # log-probs


def test_kt_coin_betting_matches_hand_computed_steps():
    # one problem, one state, two actions; G_max = 2
    p1 = torch.tensor([[[0.25, 0.75]]], dtype=torch.float64)
    policy = TabularSoftmaxPolicy.from_probs(p1)
    update = KTPolicyUpdate(policy, gradient_bound=2.0)

    def td(q):
        return TensorDict(probs=policy.probs(), q_value=torch.tensor([[q]], dtype=torch.float64), batch_size=[1])

    # t = 1: g = [1, 0]; <g, π> = 0.25; g̃ = [0.75, −0.25]; sum_g = g̃; wealth = 1 + g̃; w = g̃ (1 + g̃) / 1
    update(td([2.0, 0.0]))
    w = np.array([0.75 * 1.75, -0.25 * 0.75])
    p_hat = np.array([0.25, 0.75]) * np.maximum(w, 0)
    np.testing.assert_allclose(policy.probs()[0, 0].numpy(), p_hat / p_hat.sum(), atol=1e-12)
    assert policy.probs()[0, 0].tolist() == pytest.approx([1.0, 0.0])
    # t = 2: π = [1, 0]; g = [0, 0.5]; g̃ = [0, 0.5]; action 1 had w ≤ 0 → max(g̃, 0) = 0.5
    update(td([0.0, 1.0]))
    sum_g = np.array([0.75, -0.25 + 0.5])
    wealth = np.array([1.75, 0.75 + 0.5 * w[1]])
    w2 = sum_g * wealth / 2
    p_hat = np.array([0.25, 0.75]) * np.maximum(w2, 0)
    np.testing.assert_allclose(policy.probs()[0, 0].numpy(), p_hat / p_hat.sum(), atol=1e-12)


def test_kt_falls_back_to_the_initial_policy_when_all_bets_are_negative():
    p1 = torch.tensor([[[0.5, 0.5]]], dtype=torch.float64)
    policy = TabularSoftmaxPolicy.from_probs(p1)
    update = KTPolicyUpdate(policy, gradient_bound=1.0)
    with torch.no_grad():
        update.bet.fill_(-1.0)
    update(TensorDict(probs=p1, q_value=torch.tensor([[[0.3, -0.3]]], dtype=torch.float64), batch_size=[1]))
    # w ≤ 0 everywhere: g̃ clipped at 0 → [0.3, 0]; w = sum_g · wealth = [0.3 · (1 − 0.3), 0] → p̂ = [.., 0]
    assert policy.probs()[0, 0].tolist() == pytest.approx([1.0, 0.0])
    with torch.no_grad():
        update.bet.fill_(-1.0)
        update.sum_grad.fill_(0.0)
    update(TensorDict(probs=p1, q_value=torch.zeros(1, 1, 2, dtype=torch.float64), batch_size=[1]))
    assert policy.probs()[0, 0].tolist() == [0.5, 0.5]


def test_updates_reject_bad_hyperparameters_and_keys():
    policy = TabularSoftmaxPolicy.uniform((2,), S, A)
    with pytest.raises(ValueError, match=r"actor_optimizer.lr \(alpha_pi\) must be in"):
        NPGPolicyUpdate(policy, -1.0)
    with pytest.raises(ValueError, match="eta must be in"):
        TabularSMDPOUpdate(policy, eta=0.0, lr=1.0, inner_steps=1)
    with pytest.raises(ValueError, match="inner_steps"):
        TabularSMDPOUpdate(policy, eta=1.0, lr=1.0, inner_steps=0)
    update = NPGPolicyUpdate(policy, 0.1)
    update.set_keys(q_value="lagrangian_q")
    assert update.in_keys == ["lagrangian_q"]
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        update.set_keys(foo="bar")


def _neural_case(seed=0):
    """A stacked 2-seed Gaussian actor and critics, and a batch of their samples."""
    from torchrl.data import Bounded

    from torchrl_cmdp.modules.networks import make_actor, make_critic

    seeds = [1, 2]
    net = {"num_cells": [8], "activation": "tanh", "seeds": seeds}
    actor = make_actor(5, Bounded(-1.0, 1.0, shape=(2, 7, 3)), distribution="normal", **net)
    critic, cost_critic = make_critic(5, 1, "state_value", **net), make_critic(5, 2, "cost_value", stream=2, **net)
    g = torch.Generator().manual_seed(seed)
    td = TensorDict(observation=torch.randn(2, 7, 5, generator=g), batch_size=[2, 7])
    with torch.no_grad():
        td = actor(td)
    td["action"] = td["action"] + 0.1 * torch.randn(2, 7, 3, generator=g)
    td["advantage"] = torch.randn(2, 7, 1, generator=g)
    td["value_target"] = torch.randn(2, 7, 1, generator=g)
    td["cost_value_target"] = torch.randn(2, 7, 2, generator=g)
    return actor, critic, cost_critic, td


@pytest.mark.parametrize("name", ["smdpo", "policy_gradient", "critics"])
def test_a_loss_called_as_it_is_gives_the_functional_forms_numbers_and_gradients(name):
    from torchrl_cmdp.objectives import ConstrainedCriticLoss, LagrangianPGLoss

    actor, critic, cost_critic, td = _neural_case()
    build = {
        "smdpo": lambda f: SMDPOLoss(actor, eta=0.5, kl_estimator="ratio", reduction="none", functional=f),
        "policy_gradient": lambda f: LagrangianPGLoss(actor, problem_dims=1, reduction="mean", functional=f),
        "critics": lambda f: ConstrainedCriticLoss(critic, cost_critic, reduction="none", functional=f),
    }[name]
    results = []
    for functional in (True, False):
        loss = build(functional)
        assert loss.functional is functional
        out = loss(td.clone())
        params = list(loss.parameters())
        total = sum(v.sum() for k, v in out.items() if k.startswith("loss_"))
        results.append((out, [id(p) for p in params], torch.autograd.grad(total, params)))
    (held, held_ids, held_grads), (plain, plain_ids, plain_grads) = results
    assert held_ids == plain_ids  # the same parameters, in the same order (an optimiser's state dict carries over)
    for key in held.keys():
        assert torch.equal(held[key], plain[key])
    assert all(torch.equal(a, b) for a, b in zip(held_grads, plain_grads, strict=True))


def test_a_critic_loss_state_dict_loads_into_the_other_form():
    from torchrl_cmdp.objectives import ConstrainedCriticLoss

    _, critic, cost_critic, td = _neural_case()
    _, other_critic, other_cost_critic, _ = _neural_case()
    with torch.no_grad():
        for p in (*other_critic.parameters(), *other_cost_critic.parameters()):
            p.add_(1.0)
    for source, target in ((True, False), (False, True)):
        loaded = ConstrainedCriticLoss(other_critic, other_cost_critic, functional=target)
        loaded.load_state_dict(ConstrainedCriticLoss(critic, cost_critic, functional=source).state_dict())
        assert torch.equal(
            loaded(td.clone())["loss_critic"], ConstrainedCriticLoss(critic, cost_critic)(td)["loss_critic"]
        )
        with torch.no_grad():
            for p in (*other_critic.parameters(), *other_cost_critic.parameters()):
                p.add_(1.0)


def test_focops_loss_by_hand_on_a_categorical_policy():
    """FOCOPSLoss per sample against ``(D − r A / λ_F) · 1[D ≤ δ]`` computed here in numpy from the logits the
    collector stored (π_t) and the moved actor's (π_θ): ``D = Σ_a π_θ log(π_θ / π_t)``; a state beyond ``δ`` adds
    nothing and gets no gradient (docs/algorithms.md §FOCOPS)."""
    import numpy as np
    from torchrl.data import Categorical

    from torchrl_cmdp.modules.networks import make_actor
    from torchrl_cmdp.objectives import FOCOPSLoss

    torch.manual_seed(0)
    actor = make_actor(2, Categorical(3), num_cells=[], activation="tanh", distribution="normal").double()
    g = torch.Generator().manual_seed(3)
    obs = torch.randn(6, 2, generator=g, dtype=torch.float64)
    with torch.no_grad():
        data = actor(TensorDict(observation=obs, batch_size=[6]))
        for p in actor.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g, dtype=torch.float64))  # π_θ ≠ π_t
        new_logits = actor.module[0](data.select("observation").clone())["logits"]
    data["advantage"] = torch.randn(6, generator=g, dtype=torch.float64)

    def softmax(x):
        e = np.exp(x - x.max(-1, keepdims=True))
        return e / e.sum(-1, keepdims=True)

    p_t, p = softmax(data["logits"].numpy()), softmax(new_logits.numpy())
    a, adv = data["action"].numpy(), data["advantage"].numpy()
    D = (p * np.log(p / p_t)).sum(-1)
    r = p[np.arange(6), a] / p_t[np.arange(6), a]
    delta = float(np.median(D))  # half the states are beyond it
    expected = (D - r * adv / 1.5) * (D <= delta)

    loss = FOCOPSLoss(actor, temperature=1.5, kl_bound=delta, reduction="none")
    out = loss(data.clone())
    np.testing.assert_allclose(out["loss_objective"].detach().numpy(), expected, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out["focops_kl"].numpy(), D, rtol=1e-10)
    mean = FOCOPSLoss(actor, temperature=1.5, kl_bound=delta)(data.clone())["loss_objective"]
    assert mean.item() == pytest.approx(expected.mean(), rel=1e-10)
    outside = int(np.argmax(D))  # beyond δ: no gradient
    grads = torch.autograd.grad(out["loss_objective"][outside], list(actor.parameters()), allow_unused=True)
    assert all(gr is None or not gr.any() for gr in grads)
    inside = int(np.argmin(D))
    grads = torch.autograd.grad(
        loss(data.clone())["loss_objective"][inside], list(actor.parameters()), allow_unused=True
    )
    assert any(gr is not None and gr.abs().sum() > 0 for gr in grads)


def test_cup_projection_loss_by_hand_on_a_categorical_policy():
    """CUPProjectionLoss per sample against ``D − c · r · A`` computed here in numpy: ``D = KL(π_θ ‖ π_mid)`` from
    the policy kept by ``prepare`` (π_mid), ``r = π_θ(a) / π_t(a)`` from the collected log-probabilities
    (docs/algorithms.md §CUP)."""
    import numpy as np
    from torchrl.data import Categorical

    from torchrl_cmdp.modules.networks import make_actor
    from torchrl_cmdp.objectives import CUPProjectionLoss

    torch.manual_seed(0)
    actor = make_actor(2, Categorical(3), num_cells=[], activation="tanh", distribution="normal").double()
    g = torch.Generator().manual_seed(5)
    obs = torch.randn(6, 2, generator=g, dtype=torch.float64)
    with torch.no_grad():
        data = actor(TensorDict(observation=obs, batch_size=[6]))  # π_t: the collecting policy
        for p in actor.parameters():
            p.add_(0.2 * torch.randn(p.shape, generator=g, dtype=torch.float64))  # the reward step: π_mid
    data["advantage"] = torch.randn(6, generator=g, dtype=torch.float64)
    loss = CUPProjectionLoss(actor, cost_scale=5.95, reduction="none")
    loss.prepare(data)
    mid_logits = data["reference", "logits"].clone()
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.2 * torch.randn(p.shape, generator=g, dtype=torch.float64))  # the projection's move: π_θ
        logits = actor.module[0](data.select("observation").clone())["logits"]

    def softmax(x):
        e = np.exp(x - x.max(-1, keepdims=True))
        return e / e.sum(-1, keepdims=True)

    p_t, p_mid, p = softmax(data["logits"].numpy()), softmax(mid_logits.numpy()), softmax(logits.numpy())
    a = data["action"].numpy()
    D = (p * np.log(p / p_mid)).sum(-1)
    r = p[np.arange(6), a] / p_t[np.arange(6), a]
    out = loss(data.clone())
    np.testing.assert_allclose(out["loss_objective"].detach().numpy(), D - 5.95 * r * data["advantage"].numpy(),
                               rtol=1e-10, atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(out["kl_approx"].numpy(), D, rtol=1e-10)
    assert not np.allclose(p_mid, p_t)  # π_mid is not the collecting policy


def test_every_reduced_loss_sums_its_seeds_own_losses():
    """docs/conventions.md §seeds: with stacked seeds, a reduced loss is the sum over the seeds of each seed's loss
    on its own samples — the number a run of that seed alone gives (so a step on it is each seed's own step)."""
    from torchrl.data import Bounded

    from torchrl_cmdp.modules.networks import make_actor, make_critic
    from torchrl_cmdp.objectives import ConstrainedCriticLoss, CUPProjectionLoss, FOCOPSLoss, LagrangianPGLoss

    spec, net = Bounded(-1.0, 1.0, shape=(2,)), {"num_cells": [8], "activation": "tanh"}

    def batch(actor, seeds):
        g = torch.Generator().manual_seed(0)
        obs = torch.randn(2, 7, 3, generator=g)[[s - 1 for s in seeds]]
        with torch.no_grad():
            data = actor(TensorDict(observation=obs, batch_size=[len(seeds), 7]))
        data["advantage"] = torch.randn(2, 7, generator=g)[[s - 1 for s in seeds]]
        data["value_target"] = torch.randn(2, 7, 1, generator=g)[[s - 1 for s in seeds]]
        data["cost_value_target"] = torch.randn(2, 7, 2, generator=g)[[s - 1 for s in seeds]]
        with torch.no_grad():  # a step away from π_t, so that every term is non-trivial
            for p in actor.parameters():
                p.add_(0.1)
        return data

    def losses(seeds):
        actor = make_actor(3, spec, distribution="tanh_normal", seeds=seeds, **net)
        critics = [make_critic(3, n, k, seeds=seeds, stream=i + 1, **net)
                   for i, (n, k) in enumerate(((1, "state_value"), (2, "cost_value")))]  # fmt: skip
        data = batch(actor, seeds)
        cup = CUPProjectionLoss(actor, cost_scale=5.95, problem_dims=1)
        cup.prepare(data)
        out = [
            LagrangianPGLoss(actor, problem_dims=1)(data.clone())["loss_objective"],
            FOCOPSLoss(actor, problem_dims=1)(data.clone())["loss_objective"],
            cup(data.clone())["loss_objective"],
            ConstrainedCriticLoss(*critics, problem_dims=1)(data.clone())["loss_critic"],
        ]
        return torch.stack([x.detach() for x in out])

    both, first, second = losses([1, 2]), losses([1]), losses([2])
    torch.testing.assert_close(both, first + second, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(first, second)


def test_the_optional_entropy_term_is_torchrls_loss_entropy():
    """``entropy_coeff = β`` adds ``loss_entropy = −β H(π_θ(·|s))`` (a categorical's entropy by hand) to the sampled
    losses, per sample and reduced; β = 0 (the default) adds nothing and leaves the other outputs as they were."""
    from torchrl.data import Categorical

    from torchrl_cmdp.modules.networks import make_actor
    from torchrl_cmdp.objectives import FOCOPSLoss, LagrangianPGLoss

    torch.manual_seed(0)
    actor = make_actor(2, Categorical(3), num_cells=[], activation="tanh", distribution="normal").double()
    obs = torch.randn(5, 2, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    with torch.no_grad():
        data = actor(TensorDict(observation=obs, batch_size=[5]))
    data["advantage"] = torch.linspace(-1.0, 1.0, 5, dtype=torch.float64)
    probs = torch.softmax(data["logits"], -1)
    entropy = -(probs * probs.log()).sum(-1)  # at θ = θ_t
    loss = SMDPOLoss(actor, 0.5, reduction="none", entropy_coeff=0.1)
    torch.testing.assert_close(loss(data.clone())["loss_entropy"], -0.1 * entropy, rtol=1e-12, atol=1e-14)
    for cls in (LagrangianPGLoss, FOCOPSLoss):
        out = cls(actor, entropy_coeff=0.1)(data.clone())
        assert out["loss_entropy"].item() == pytest.approx((-0.1 * entropy).mean().item(), rel=1e-12)
        plain = cls(actor)(data.clone())
        assert "loss_entropy" not in plain.keys() and plain["loss_objective"].item() == out["loss_objective"].item()
