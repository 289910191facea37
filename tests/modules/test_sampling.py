"""PerProblemSampler draws, bit for bit, what each problem's own distribution draws from its own stream
(docs/conventions.md §seeds), whether it takes the batched path (Gaussian, Categorical) or the per-problem one."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_cmdp.modules.networks import make_actor
from torchrl_cmdp.modules.sampling import PerProblemSampler, sample_per_problem

SEEDS = [3, 1, 7]


def _actor(distribution: str, seeds):
    shape = () if seeds is None else (len(seeds), 5)
    if distribution == "categorical":
        spec = Categorical(4, shape=shape)
    else:
        spec = Bounded(-1.0, 1.0, shape=(*shape, 2))
    return make_actor(6, spec, num_cells=[8], activation="tanh", distribution=distribution, seeds=seeds)


def _reference(actor, td, states):
    """Problem by problem: the actor's distribution on the problem's slice, sampled from the global generator
    set to the problem's state (the draws of a batch of one after ``torch.manual_seed``)."""
    build = actor.module[-1]
    with torch.no_grad():
        params = actor.get_dist_params(td)
    actions, log_probs = [], []
    with torch.random.fork_rng(devices=[]):
        for p, row in enumerate(params.unbind(0)):
            torch.set_rng_state(states[p])
            dist = build.get_dist(row)
            actions.append(dist.sample())
            log_probs.append(dist.log_prob(actions[-1]))
            states[p] = torch.get_rng_state()
    return torch.stack(actions), torch.stack(log_probs)


@pytest.mark.parametrize("distribution", ["normal", "categorical", "tanh_normal"])
def test_each_problem_draws_its_own_distributions_sample_from_its_own_stream(distribution):
    actor = _actor(distribution, SEEDS)
    sampler = PerProblemSampler(actor, len(SEEDS))
    sampler.seed_problems(SEEDS)
    states = [torch.Generator().manual_seed(s).get_state() for s in SEEDS]
    td = TensorDict(observation=torch.randn(len(SEEDS), 5, 6), batch_size=[len(SEEDS), 5])
    for _ in range(3):  # the streams move on from call to call
        out = sampler(td.clone())
        action, log_prob = _reference(actor, td, states)
        assert torch.equal(out["action"], action)
        # the log-probability of those actions is the batch's arithmetic: a transcendental function (log, atanh,
        # softplus) on [3, 5, 2] and on [5, 2] may take different SIMD paths (AVX2's vector tail), one ulp apart
        torch.testing.assert_close(out["action_log_prob"], log_prob, rtol=1e-6, atol=1e-6)
    assert all(torch.equal(sampler.rng_states[p], states[p]) for p in range(len(SEEDS)))


@pytest.mark.parametrize("distribution", ["normal", "categorical"])
def test_without_a_problem_dim_the_batch_draws_what_a_plain_actor_draws_after_manual_seed(distribution):
    actor = _actor(distribution, None)
    sampler = PerProblemSampler(actor, None)
    sampler.seed_problems([5])
    td = TensorDict(observation=torch.randn(9, 6), batch_size=[9])
    out = sampler(td.clone())
    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.RANDOM):
        torch.manual_seed(5)
        plain = actor(td.clone())
    assert torch.equal(out["action"], plain["action"])
    assert torch.equal(out["action_log_prob"], plain["action_log_prob"])


def test_families_without_a_batched_draw_are_left_to_the_per_problem_path():
    dist = torch.distributions.Exponential(torch.ones(2, 3))
    assert sample_per_problem(dist, [torch.Generator(), torch.Generator()]) is None
