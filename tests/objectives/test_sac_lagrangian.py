"""SAC-Lagrangian's loss, replay and update by hand on a tiny problem (docs/off_policy.md)."""

import copy
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate

from torchrl_cmdp.constraints import Constraint, ConstraintSet
from torchrl_cmdp.data import PerSeedSampler, make_replay_buffer
from torchrl_cmdp.data.replay import as_elements
from torchrl_cmdp.modules.networks import make_actor, make_qvalue
from torchrl_cmdp.modules.sampling import UniformWarmup
from torchrl_cmdp.objectives.sac_lagrangian import SACLagrangianLoss
from torchrl_cmdp.optim.adam import ProblemAdam
from torchrl_cmdp.optim.per_seed import PerSeedStep
from torchrl_cmdp.streams import ProblemNoise
from torchrl_cmdp.trainers.off_policy import OffPolicySchedule, q_cost_scale
from torchrl_cmdp.updates.off_policy import ReplayUpdate, updates_per_batch

OBS, ACT, B, CELLS = 3, 2, 4, [5]
SEEDS = [7, 11]
GAMMA, ALPHA = 0.9, 0.3


def _parts(seeds=SEEDS, constraints=None, **loss_kwargs):
    P = len(seeds)
    spec = Bounded(-torch.ones(P, 1, ACT), torch.ones(P, 1, ACT), shape=(P, 1, ACT))
    net = {"num_cells": CELLS, "activation": "relu", "seeds": seeds}
    actor = make_actor(OBS, spec, distribution="tanh_normal", init_std=1.0, **net)
    q = make_qvalue(OBS, ACT, 1, "state_action_value", members=2, stream=1, **net)
    qc = make_qvalue(OBS, ACT, 1, "cost_action_value", members=2, stream=2, **net)
    constraints = constraints or ConstraintSet([Constraint(25.0, "cost", "velocity")])
    kwargs = {"gamma": GAMMA, "alpha": ALPHA, **loss_kwargs}
    loss = SACLagrangianLoss(actor, q, qc, constraints, noise=ProblemNoise(P), **kwargs)
    return actor, q, qc, loss


def _batch(P, seed=0, terminated=None, lam=0.5):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        observation=torch.randn(P, B, OBS, generator=g),
        action=torch.rand(P, B, ACT, generator=g) * 2 - 1,
        lagrange_multiplier=torch.full((P, B, 1), lam),
        next=TensorDict(
            observation=torch.randn(P, B, OBS, generator=g),
            reward=torch.randn(P, B, 1, generator=g),
            cost=torch.rand(P, B, 1, generator=g),
            terminated=torch.zeros(P, B, 1, dtype=torch.bool) if terminated is None else terminated,
            batch_size=[P, B],
        ),
        batch_size=[P, B],
    )


def _mlp(layers, p, j, x):
    """Seed ``p``'s member ``j`` of a stacked MLP, by hand: ``relu(x W₁ + b₁) W₂ + b₂``."""
    linears = [m for m in layers if hasattr(m, "weight")]
    for i, layer in enumerate(linears):
        w = layer.weight[p] if layer.weight.ndim == 3 else layer.weight[p, j]
        b = layer.bias[p] if layer.bias.ndim == 2 else layer.bias[p, j]
        x = x @ w + b
        if i < len(linears) - 1:
            x = torch.relu(x)
    return x


def _q(critic, p, j, s, a):
    return _mlp(critic.module.net, p, j, torch.cat([s, a], -1))


def _tanh_normal(actor, p, s, eps):
    """``a = tanh(μ + σε)`` and ``log π(a|s) = Σ [log N(u; μ, σ) − log(1 − tanh² u)]`` for seed ``p``, by hand from
    the actor's ``(μ, σ)`` network."""
    td = TensorDict(observation=s.unsqueeze(0).expand(len(SEEDS), *s.shape), batch_size=[len(SEEDS), s.shape[0]])
    actor.get_dist(td)
    loc, scale = td["loc"][p], td["scale"][p]
    u = loc + scale * eps
    log_normal = -0.5 * ((u - loc) / scale) ** 2 - scale.log() - 0.5 * math.log(2 * math.pi)
    return torch.tanh(u), (log_normal - torch.log1p(-(torch.tanh(u) ** 2))).sum(-1)


def _noise(seed, draws):
    g = torch.Generator().manual_seed(seed)
    return [torch.empty(B, ACT).normal_(generator=g) for _ in range(draws)]


def test_the_critic_targets_and_losses_by_hand():
    actor, q, qc, loss = _parts()
    terminated = torch.zeros(2, B, 1, dtype=torch.bool)
    terminated[1, 2] = True  # no bootstrap there: y = r, y_c = c
    td = _batch(2, terminated=terminated)
    loss.noise.seed_problems(SEEDS)
    out = loss.critic_losses(td)
    for p, seed in enumerate(SEEDS):
        (eps,) = _noise(seed, 1)
        s, a, s2 = td["observation"][p], td["action"][p], td["next", "observation"][p]
        a2, logp2 = _tanh_normal(actor, p, s2, eps)
        tq = loss.target_qvalue_network
        live = 1.0 - td["next", "terminated"][p].float()[:, 0]
        next_q = torch.minimum(_q(tq, p, 0, s2, a2), _q(tq, p, 1, s2, a2))[:, 0]
        y = td["next", "reward"][p, :, 0] + GAMMA * live * (next_q - ALPHA * logp2)
        tqc = loss.target_cost_qvalue_network
        next_qc = 0.5 * (_q(tqc, p, 0, s2, a2) + _q(tqc, p, 1, s2, a2))[:, 0]
        y_c = td["next", "cost"][p, :, 0] + GAMMA * live * next_qc
        loss_q = sum(((_q(q, p, j, s, a)[:, 0] - y) ** 2).mean() for j in range(2))
        loss_qc = sum(((_q(qc, p, j, s, a)[:, 0] - y_c) ** 2).mean() for j in range(2))
        assert out["loss_qvalue"][p].item() == pytest.approx(loss_q.item(), rel=1e-4)
        assert out["loss_cost_qvalue"][p].item() == pytest.approx(loss_qc.item(), rel=1e-4)


@pytest.mark.parametrize("rescale", [True, False])
def test_the_actor_loss_by_hand_with_the_multiplier(rescale):
    actor, q, qc, loss = _parts(rescale=rescale)
    lam = 0.5
    td = _batch(2, lam=lam)
    loss.noise.seed_problems(SEEDS)
    out = loss.actor_losses(td)
    for p, seed in enumerate(SEEDS):
        (eps,) = _noise(seed, 1)
        s = td["observation"][p]
        a, logp = _tanh_normal(actor, p, s, eps)
        q_min = torch.minimum(_q(q, p, 0, s, a), _q(q, p, 1, s, a))[:, 0]
        q_c = 0.5 * (_q(qc, p, 0, s, a) + _q(qc, p, 1, s, a))[:, 0]
        # a cost constraint: σ = −1, so the actor minimises α log π − Q_r + λ Q_c (÷ (1 + λ))
        expected = (ALPHA * logp - q_min + lam * q_c).mean() / ((1 + lam) if rescale else 1.0)
        assert out["loss_actor"][p].item() == pytest.approx(expected.item(), rel=1e-4, abs=1e-6)
        assert out["actor_entropy"][p].item() == pytest.approx(-logp.mean().item(), rel=1e-4)
        assert out["cost_action_value"][p, 0].item() == pytest.approx(q_c.mean().item(), rel=1e-4)
    assert torch.equal(out["loss_alpha"], torch.zeros(2))


def test_a_utility_constraint_enters_the_actor_loss_with_the_other_sign():
    cost_form = _parts(constraints=ConstraintSet([Constraint(1.0, "cost", "c")]))[-1]
    utility = _parts(constraints=ConstraintSet([Constraint(1.0, "utility", "u")]))[-1]
    td = _batch(2, lam=2.0)
    outs = []
    for loss in (cost_form, utility):
        loss.noise.seed_problems(SEEDS)
        outs.append(loss.actor_losses(td))
    # (α log π − Q + λ Q_c) / 3 and (α log π − Q − λ Q_c) / 3 differ by 2 λ Q_c / 3
    difference = outs[0]["loss_actor"] - outs[1]["loss_actor"]
    assert torch.allclose(difference, 2 * 2.0 * outs[0]["cost_action_value"][:, 0] / 3.0, atol=1e-5)


def test_the_temperature_loss_per_seed():
    loss = _parts(auto_alpha=True)[-1]
    loss.noise.seed_problems(SEEDS)
    out = loss.actor_losses(_batch(2))
    # TorchRL's −log α (log π + H̄), H̄ = −dim(A), per seed
    expected = -math.log(ALPHA) * (-ACT - out["actor_entropy"])
    assert torch.allclose(out["loss_alpha"].detach(), expected, atol=1e-5)
    assert loss.log_alpha.shape == (2,) and loss.log_alpha.requires_grad


def test_a_seed_in_a_batch_gets_the_losses_it_gets_alone():
    both, alone = _parts(seeds=SEEDS)[-1], _parts(seeds=SEEDS[1:])[-1]
    td = _batch(2)
    for loss in (both, alone):
        SoftUpdate(loss, tau=0.1)  # the losses' target copies have their updater (TorchRL warns without one)
        loss.noise.seed_problems(SEEDS if loss is both else SEEDS[1:])
    a, b = both(td), alone(td[1:])
    for key in ("loss_qvalue", "loss_cost_qvalue", "loss_actor"):
        assert torch.allclose(a[key][1:], b[key], rtol=1e-5, atol=1e-6)


def test_the_per_seed_sampler_draws_each_seeds_rows_from_its_own_stream():
    replay = make_replay_buffer(50, 2, 6)
    data = TensorDict(x=torch.arange(2 * 3 * 4).reshape(2, 3, 4, 1).float(), batch_size=[2, 3, 4])
    replay.extend(as_elements(data))
    assert len(replay) == 12  # 3 envs × 4 steps, each an element of batch [2]
    replay.sampler.seed_problems([5, 9])
    sample = replay.sample()
    for p, seed in enumerate([5, 9]):
        rows = torch.randint(12, (6,), generator=torch.Generator().manual_seed(seed))
        assert torch.equal(sample["x"][p, :, 0], as_elements(data)["x"][rows, p, 0])


@pytest.mark.parametrize("filled", [12, 20])  # part of the storage, and all of it after the writer wrapped round
def test_the_per_seed_storage_reads_what_torchrls_storage_reads(filled):
    """PerSeedStorage's flat gather at (rows, seeds) pairs gives TorchRL's LazyTensorStorage's elements bit for bit
    (nested keys, dtypes and batch sizes; TorchRL's own index key too); rows past the filled part are an error."""
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from torchrl_cmdp.data import PerSeedStorage

    g = torch.Generator().manual_seed(0)
    data = TensorDict(
        observation=torch.randn(2, 3, 8, 4, generator=g),
        next=TensorDict(cost=torch.rand(2, 3, 8, 2, generator=g), terminated=torch.rand(2, 3, 8, 1, generator=g) > 0.5),
        batch_size=[2, 3, 8],
    )
    elements = as_elements(data)[:filled]
    buffers = [
        TensorDictReplayBuffer(storage=storage(16), batch_size=5) for storage in (LazyTensorStorage, PerSeedStorage)
    ]
    for buffer in buffers:
        buffer.extend(elements)
    ours, torchrl = buffers[1].storage, buffers[0].storage
    rows = torch.randint(len(ours), (2, 5), generator=g)
    index = (rows, torch.arange(2).unsqueeze(-1).expand_as(rows))
    a, b = ours.get(index), torchrl.get(index)
    assert a.batch_size == b.batch_size == (2, 5) and a["next"].batch_size == b["next"].batch_size
    assert set(a.keys(True, True)) == set(b.keys(True, True)) >= {"observation", ("next", "cost"), "index"}
    assert all(torch.equal(a[k], b[k]) and a[k].dtype == b[k].dtype for k in b.keys(True, True))
    assert torch.equal(ours.get(slice(0, 3))["observation"], torchrl.get(slice(0, 3))["observation"])  # TorchRL's get
    with pytest.raises(IndexError, match=f"rows up to {len(ours)} asked of a buffer holding {len(ours)}"):
        ours.get((torch.tensor([[0], [len(ours)]]), torch.tensor([[0], [1]])))


@pytest.mark.parametrize(
    "call,message",
    [
        (lambda: make_replay_buffer(10, 2, 11), "replay.batch_size (11) must be at most replay.capacity (10)"),
        (lambda: make_replay_buffer(0, 2, 1), "replay.capacity"),
        (lambda: updates_per_batch(0.0, 100), "utd_ratio"),
        (lambda: PerSeedSampler(0), "n_seeds"),
    ],
)
def test_bad_replay_settings_are_named(call, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        call()


def _update(seeds=SEEDS, **kwargs):
    actor, q, qc, loss = _parts(seeds=seeds)
    replay = make_replay_buffer(100, len(seeds), B)

    def step(params):
        return PerSeedStep(ProblemAdam(params, lr=1e-2), 40.0, 1)

    update = ReplayUpdate(loss, replay, step(loss.actor_parameters()), step(loss.critic_parameters()), None, **kwargs)
    data = _batch(len(seeds), seed=3).unsqueeze(-1).expand(len(seeds), B, 2).clone()  # [P, N=B, T=2]
    data = data.exclude("lagrange_multiplier")
    update.extend(data)
    return update


def test_the_update_steps_critics_then_actor_and_moves_the_targets_by_tau():
    update = _update(tau=0.25, policy_delay=1)
    loss = update.loss
    target_before = [p.clone() for p in loss.target_qvalue_network.parameters()]
    update.seed_problems(SEEDS)
    update.start(torch.tensor([False, True]))  # seed 2 is isolated: nothing of it steps
    actor_before = [p.clone() for p in loss.actor_parameters()]
    critic_before = [p.clone() for p in loss.critic_parameters()]
    update.step(1, torch.full((2, 1), 0.5))
    result = update.finish()
    assert set(result) >= {"loss_qvalue", "loss_cost_qvalue", "loss_actor", "alpha", "diverged"}
    now_params = loss.actor_parameters() + loss.critic_parameters()
    for before, now in zip(actor_before + critic_before, now_params, strict=True):
        assert torch.equal(before[1], now[1]) and not torch.equal(before[0], now[0])
    # SoftUpdate: θ' ← (1 − τ) θ' + τ θ
    targets, sources = loss.target_qvalue_network.parameters(), loss.qvalue_network.parameters()
    for old, target, source in zip(target_before, targets, sources, strict=True):
        assert torch.allclose(target, 0.75 * old + 0.25 * source)


def test_the_actor_steps_every_policy_delay_critic_steps():
    update = _update(tau=0.005, policy_delay=2)
    update.seed_problems(SEEDS)
    update.start(torch.zeros(2, dtype=torch.bool))
    actor_before = [p.clone() for p in update.loss.actor_parameters()]
    update.step(1, torch.zeros(2, 1))
    assert all(torch.equal(a, b) for a, b in zip(actor_before, update.loss.actor_parameters(), strict=True))
    update.step(1, torch.zeros(2, 1))
    assert not all(torch.equal(a, b) for a, b in zip(actor_before, update.loss.actor_parameters(), strict=True))
    assert update.counts["loss_qvalue"] == 2 and update.counts["loss_actor"] == 1


def test_the_update_state_resumes_the_buffer_and_its_streams_exactly():
    first = _update(tau=0.1)
    first.seed_problems(SEEDS)
    first.start(torch.zeros(2, dtype=torch.bool))
    first.step(2, torch.zeros(2, 1))
    state = copy.deepcopy(first.state_dict())  # as a checkpoint file holds it: no tensor shared with `first`
    second = _update(tau=0.1)
    second.replay.empty()
    second.load_state_dict(state)
    assert len(second.replay) == len(first.replay) == B * 2
    for u in (first, second):
        u.start(torch.zeros(2, dtype=torch.bool))
        u.step(2, torch.zeros(2, 1))
    for a, b in zip(first.loss.parameters(), second.loss.parameters(), strict=True):
        assert torch.equal(a, b)


def test_the_warmup_draws_uniform_actions_per_seed_and_the_policy_after():
    actor = _parts()[0]
    spec = Bounded(-2 * torch.ones(2, 1, ACT), 2 * torch.ones(2, 1, ACT), shape=(2, 1, ACT))
    from torchrl_cmdp.modules.sampling import PerProblemSampler

    warm = UniformWarmup(PerProblemSampler(actor, 2), spec, 2)
    warm.seed_problems(SEEDS)
    td = TensorDict(observation=torch.zeros(2, 3, OBS), batch_size=[2, 3])
    out = warm(td.clone())
    for p, seed in enumerate(SEEDS):
        g = torch.Generator().manual_seed(hash((seed, 2)) % (2**31 - 1))
        assert torch.equal(out["action"][p], -2 + 4 * torch.rand(3, ACT, generator=g))
    assert torch.allclose(out["action_log_prob"], torch.full((2, 3), -ACT * math.log(4.0)))
    warm.warm = False
    assert warm(td.clone())["action"].abs().max() <= 2.0


def test_the_schedule_and_the_q_cost_scale():
    schedule = OffPolicySchedule(updates=3, warmup_iterations=1, dual_signal="q_cost", dual_steps="per_update",
                                 q_cost_scale=q_cost_scale(0.99, 1000))  # fmt: skip
    assert schedule.chunks == [1, 1, 1]
    assert schedule.cost_signal(torch.zeros(1), {}) is None
    # T (1 − γ) / (1 − γ^T): 1000 · 0.01 / (1 − 0.99^1000)
    assert schedule.q_cost_scale == pytest.approx(10.0 / (1 - 0.99**1000))
    assert torch.allclose(
        schedule.cost_signal(None, {"cost_action_value": torch.ones(1)}), torch.tensor([10.0 / (1 - 0.99**1000)])
    )
    with pytest.raises(ValueError, match="algorithm.dual_signal must be one of"):
        OffPolicySchedule(updates=1, warmup_iterations=0, dual_signal="x", dual_steps="per_update", q_cost_scale=1.0)


def test_a_seed_whose_loss_stops_being_finite_diverges_alone():
    update = _update(tau=0.1, policy_delay=1)
    update.replay.empty()
    elements = _batch(2, seed=3).unsqueeze(-1).expand(2, B, 2).clone().exclude("lagrange_multiplier")
    elements["next", "reward"][1] = float("nan")  # seed 2's transitions only
    update.extend(elements)
    update.seed_problems(SEEDS)
    update.start(torch.zeros(2, dtype=torch.bool))
    before = [p.clone() for p in update.loss.critic_parameters()]
    update.step(2, torch.zeros(2, 1))
    result = update.finish()
    assert result["diverged"].tolist() == [False, True]
    for old, now in zip(before, update.loss.critic_parameters(), strict=True):
        assert torch.equal(old[1], now[1]) and not torch.equal(old[0], now[0])
        assert torch.isfinite(now).all()
