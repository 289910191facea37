import numpy as np
import pytest
import torch
from scipy import stats
from tensordict import TensorDict

from benchmarks.bench_cbp_reference import reference_cbp_model_free
from tests.conftest import DUAL, random_cmdp
from torchrl_cmdp.envs import GridWorldCMDP, gridworld_model
from torchrl_cmdp.estimators import CollectorSampler, EstimatorConfig, GenerativeSampler, TDEstimator
from torchrl_cmdp.exact import evaluate_policies
from torchrl_cmdp.modules import TabularSoftmaxPolicy
from torchrl_cmdp.trainers import run_tabular_sweep

LAYOUT = {
    "observation",
    "action",
    ("next", "observation"),
    ("next", "action"),
    ("next", "reward"),
    ("next", "cost"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
}


def _policies(probs):
    """The estimators' input: the policies ``probs [B, S, A]`` in a TensorDict ``[B]``."""
    return TensorDict(probs=probs, batch_size=probs.shape[:1])


def _policy(batch, S, A, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.softmax(torch.randn(batch, S, A, generator=g, dtype=torch.float64), -1)


def _chi2_ok(counts, probs, level=1e-4):
    keep = probs > 0
    assert counts[~keep].sum() == 0, "a zero-probability outcome was drawn"
    expected = counts.sum() * probs[keep]
    chi2 = (((counts[keep] - expected) ** 2) / expected).sum().item()
    return chi2 < stats.chi2.ppf(1 - level, max(int(keep.sum()) - 1, 1))


def test_generative_sampler_layout_and_frequencies():
    model = random_cmdp(2, n_states=4, n_actions=3)
    probs = _policy(2, 4, 3)
    td = GenerativeSampler(model, seeds=[1, 2]).sample(probs, 60000)
    assert td.batch_size == (2, 60000) and set(td.keys(True, True)) == LAYOUT
    s, a, s2, a2 = td["observation"][0], td["action"][0], td["next", "observation"][0], td["next", "action"][0]
    pair = s * 3 + a
    assert _chi2_ok(torch.bincount(pair, minlength=12).double(), torch.full((12,), 1 / 12, dtype=torch.float64))
    for p in range(12):  # s' ~ P(·|s, a)
        hits = s2[pair == p]
        assert _chi2_ok(torch.bincount(hits, minlength=4).double(), model.P[p // 3, p % 3])
    for state in range(4):  # a' ~ π(·|s')
        hits = a2[s2 == state]
        assert _chi2_ok(torch.bincount(hits, minlength=3).double(), probs[0, state])
    assert torch.equal(td["next", "reward"][0, :, 0], model.reward[s, a])
    assert torch.equal(td["next", "cost"][0], model.cost[s, a])


def test_generative_streams_are_per_entry():
    model = gridworld_model(0.9)
    probs = _policy(3, 25, 4)
    both = GenerativeSampler(model, seeds=[4, 9, 4]).sample(probs, 500)
    alone = GenerativeSampler(model, seeds=[9]).sample(probs[1:2], 500)
    assert torch.equal(both[1]["observation"], alone[0]["observation"])
    assert torch.equal(both[1]["next", "action"], alone[0]["next", "action"])
    assert torch.equal(both[0]["action"], both[2]["action"])  # same seed, same stream


def test_collector_path_is_consistent_with_the_policy_and_P():
    torch.manual_seed(0)
    env = GridWorldCMDP(batch_size=(2,), seed=3, dtype=torch.float64)
    logits = torch.log(_policy(2, 25, 4, seed=5))
    policy = TabularSoftmaxPolicy(logits)
    sampler = CollectorSampler(env, policy)
    td = sampler.sample(policy.probs(), 4000)
    assert td.batch_size == (2, 4000) and set(td.keys(True, True)) == LAYOUT
    s, a, s2 = td["observation"], td["action"], td["next", "observation"]
    assert torch.equal(s2, env.P[s, a].argmax(-1))  # deterministic gridworld moves and teleports
    assert torch.equal(s[:, 1:], s2[:, :-1])  # consecutive on-policy transitions
    assert torch.allclose(td["next", "reward"][..., 0], env.r[s, a])
    probs = policy.probs()
    for b in range(2):
        for state in (13, 21):  # the teleport targets are visited often
            hits = a[b][s[b] == state]
            assert len(hits) > 50 and _chi2_ok(torch.bincount(hits, minlength=4).double(), probs[b, state])
    # in-place policy updates reach the collector
    with torch.no_grad():
        policy.logits[:] = torch.tensor([0.0, -1e9, -1e9, -1e9])
    assert sampler.sample(policy.probs(), 200)["action"].eq(0).all()
    sampler.shutdown()


def test_td_approaches_the_exact_q():
    model = random_cmdp(0, n_states=3, n_actions=2, gamma=0.5)
    R = 200
    probs = _policy(1, 3, 2).expand(R, 3, 2).contiguous()
    out = TDEstimator(model, GenerativeSampler(model, range(R)), n_samples=3000)(_policies(probs))
    exact = evaluate_policies(model, probs[:1])
    for key in ("q_reward", "q_cost", "j_reward", "j_cost"):
        est, ref = out[key], exact[key][0]
        se = est.std(0) / R**0.5
        assert ((est.mean(0) - ref).abs() <= 4 * se + 2e-3).all(), key
        assert (est.std(0) < 0.1 * ref.abs().clamp_min(1)).all(), key  # constant-step TD: small, finite spread


def test_blocked_updates_keep_the_bias_and_spread_of_one_at_a_time_updates():
    # same random stream for both: the difference is the blocking alone
    model = random_cmdp(0, n_states=3, n_actions=2, gamma=0.9)
    R = 1000
    probs = torch.full((R, 3, 2), 0.5, dtype=torch.float64)
    serial = TDEstimator(model, GenerativeSampler(model, range(R)), n_samples=300, block_size=1)(_policies(probs))
    blocked = TDEstimator(model, GenerativeSampler(model, range(R)), n_samples=300)(_policies(probs))  # 2|S||A| = 12
    for key in ("q_reward", "q_cost"):
        sd = serial[key].std(0)
        assert ((blocked[key].mean(0) - serial[key].mean(0)).abs() <= 0.05 * sd).all(), key
        ratio = blocked[key].std(0) / sd
        assert ((ratio > 0.98) & (ratio < 1.02)).all(), key


def test_a_block_of_one_is_the_seed_loop():
    model = random_cmdp(1, n_states=3, n_actions=2)
    probs = _policy(1, 3, 2)
    est = TDEstimator(model, GenerativeSampler(model, [5]), n_samples=20, block_size=1)
    out = est(_policies(probs))
    td = GenerativeSampler(model, [5]).sample(probs, est.n_updates)[0]
    q = np.zeros((3, 2, 2))
    sig = torch.cat([td["next", "reward"], td["next", "cost"]], -1).numpy()
    for i in range(est.n_updates):  # the reference code's pure-Python loop
        s, a = int(td["observation"][i]), int(td["action"][i])
        s2, a2 = int(td["next", "observation"][i]), int(td["next", "action"][i])
        q[s, a] += 0.01 * (sig[i] + model.gamma * q[s2, a2] - q[s, a])
    np.testing.assert_allclose(out["q_reward"][0].numpy(), q[..., 0], atol=1e-14)
    np.testing.assert_allclose(out["q_cost"][0, ..., 0].numpy(), q[..., 1], atol=1e-14)


def test_blocks_are_applied_from_the_q_before_them():
    # a block of b updates: every TD error from the Q̂ before the block, then summed (the NumPy loop below),
    # on the transitions the sampler returns; the fused path decodes the same draws inside the TD pass
    model = random_cmdp(2, n_states=3, n_actions=2)
    probs, block = _policy(2, 3, 2, seed=3), 5
    est = TDEstimator(model, GenerativeSampler(model, [4, 9]), n_samples=7, block_size=block, chunk_size=17)
    out = est(_policies(probs))
    q = np.zeros((2, 3, 2, 2))
    sampler = GenerativeSampler(model, [4, 9])
    for n in (17, 17, 8):  # 42 = 3·2·7 updates per entry, in chunks of 17; blocks restart at each chunk
        td = sampler.sample(probs, n)
        sig = torch.cat([td["next", "reward"], td["next", "cost"]], -1).numpy()
        s, a = td["observation"].numpy(), td["action"].numpy()
        s2, a2 = td["next", "observation"].numpy(), td["next", "action"].numpy()
        for b in range(2):
            for start in range(0, n, block):
                rows = range(start, min(start + block, n))
                target = [sig[b, t] + model.gamma * q[b, s2[b, t], a2[b, t]] for t in rows]
                delta = [0.01 * (x - q[b, s[b, t], a[b, t]]) for x, t in zip(target, rows, strict=True)]
                for t, d in zip(rows, delta, strict=True):
                    q[b, s[b, t], a[b, t]] += d
    np.testing.assert_allclose(out["q_reward"].numpy(), q[..., 0], atol=1e-15)
    np.testing.assert_allclose(out["q_cost"][..., 0].numpy(), q[..., 1], atol=1e-15)


def test_td_numbers_do_not_depend_on_the_thread_count():
    model = gridworld_model(0.9)
    probs = _policy(3, 25, 4, seed=1)
    threads = torch.get_num_threads()
    try:
        outs = []
        for n_threads in (1, 2):
            torch.set_num_threads(n_threads)
            outs.append(TDEstimator(model, GenerativeSampler(model, [1, 2, 3]), n_samples=50)(_policies(probs)))
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(outs[0]["q_reward"], outs[1]["q_reward"]) and torch.equal(outs[0]["q_cost"], outs[1]["q_cost"])


def test_collector_transitions_go_through_the_same_updates():
    # TD over the transitions of any sampler (here the generative one's, replayed) equals the fused path
    model = random_cmdp(3, n_states=4, n_actions=3)
    probs = _policy(2, 4, 3, seed=5)
    fused = TDEstimator(model, GenerativeSampler(model, [1, 2]), n_samples=30)(_policies(probs))

    class Replay:
        def __init__(self):
            self.inner = GenerativeSampler(model, [1, 2])

        def sample(self, probs, n):
            return self.inner.sample(probs, n)

    replayed = TDEstimator(model, Replay(), n_samples=30)(_policies(probs))
    assert torch.equal(fused["q_reward"], replayed["q_reward"]) and torch.equal(fused["q_cost"], replayed["q_cost"])


@pytest.mark.parametrize("algorithm", ["smdpo", "gda", "cbp"])
def test_short_model_free_runs_improve_og_and_stay_near_feasible(algorithm):
    estimator = EstimatorConfig("td", n_samples=100, step_size=0.01, chunk_size=50_000, sampler="generative")
    result = run_tabular_sweep(
        gridworld_model(0.9), algorithm, seeds=[1, 2], iterations=200, estimator=estimator, progress=False, **DUAL
    )
    table = result.table
    assert {"j_r_hat", "j_c_hat", "n_samples"} <= set(table.names) and (table["estimator"] == "td").all()
    last = table.where(table["iteration"] > 150)
    for seed in (1, 2):
        rows = last.where(last["seed"] == seed)
        og0 = table["og"][(table["seed"] == seed) & (table["iteration"] == 0)][0]
        assert rows["og"].mean() < 0.6 * og0
        assert rows["cv"].mean() < 0.1
    again = run_tabular_sweep(
        gridworld_model(0.9), algorithm, seeds=[1, 2], iterations=200, estimator=estimator, progress=False, **DUAL
    )
    assert np.array_equal(again.table["og"], table["og"]) and np.array_equal(again.table["j_c_hat"], table["j_c_hat"])


def test_model_free_defaults_are_table_2_and_batching_keeps_the_numbers():
    estimator = EstimatorConfig("td", n_samples=30, step_size=0.01, chunk_size=50_000, sampler="generative")
    batched = run_tabular_sweep(
        gridworld_model(0.9),
        "smdpo",
        seeds=[1, 2],
        iterations=5,
        estimator=estimator,
        grid={"eta": [0.1, 1.0]},
        progress=False,
        **DUAL,
    )
    assert batched.configs[0] == {
        "actor_optimizer.lr": 1.0,
        "dual.lr": 0.1,
        "eta": 0.1,
        "inner_steps": 100,
        "state_weighting": "initial",
    }
    single = run_tabular_sweep(
        gridworld_model(0.9),
        "smdpo",
        seeds=[2],
        iterations=5,
        estimator=estimator,
        hyperparameters={"eta": 1.0},
        progress=False,
        **DUAL,
    )
    rows = batched.table.where((batched.table["eta"] == 1.0) & (batched.table["seed"] == 2))
    np.testing.assert_allclose(rows["j_c_hat"].astype(float), single.table["j_c_hat"], atol=1e-12)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(name="mc"), r"unknown estimator 'mc'; choose one of \['exact', 'td'\]"),
        (dict(name="td", n_samples=0), "n_samples must be an integer >= 1, got 0"),
        (dict(name="td", n_samples=-5), "n_samples must be an integer >= 1"),
        (dict(name="td", step_size=0.0), r"step_size \(TD alpha\) must be in \(0.0, 1.0\]"),
        (dict(name="td", step_size=1.5), r"step_size \(TD alpha\) must be in \(0.0, 1.0\], got \[1.5\]"),
        (dict(name="td", sampler="mcmc"), "unknown sampler 'mcmc'"),
        (dict(name="td", block_size=0), "block_size must be an integer >= 1"),
        (dict(name="td", n_samples=None), "estimator 'td' needs n_samples"),
    ],
)
def test_bad_estimator_input_is_rejected(kwargs, match):
    td = dict(n_samples=100, step_size=0.01, chunk_size=50_000, sampler="generative")  # the recipe's td.yaml
    with pytest.raises(ValueError, match=match):
        EstimatorConfig(**({**td, **kwargs} if kwargs["name"] == "td" else kwargs))


def test_occupancy_weighting_needs_the_exact_estimator():
    with pytest.raises(ValueError, match="needs estimator 'exact'"):
        run_tabular_sweep(
            gridworld_model(0.9),
            "smdpo",
            estimator=EstimatorConfig("td", n_samples=10, step_size=0.01, chunk_size=50_000, sampler="generative"),
            hyperparameters={"state_weighting": "occupancy"},
            progress=False,
            seeds=[1, 2, 3, 4, 5],
            iterations=1500,
            **DUAL,
        )


def test_model_free_cbp_is_the_reference_loop_on_the_same_stream():
    # issue #14: given a random stream, our TD → COCOB → KT path is the reference code's loop, number for number
    model = gridworld_model(0.9)
    estimator = EstimatorConfig(
        name="td", n_samples=5, block_size=1, step_size=0.01, chunk_size=50_000, sampler="generative"
    )
    ours = run_tabular_sweep(
        model, "cbp", seeds=[1], iterations=30, hyperparameters={"dual": {"alpha": 5.0}}, progress=False,
        estimator=estimator, **DUAL
    ).table  # fmt: skip
    reference_og, _ = reference_cbp_model_free(model, 1, n=5, iterations=30)
    np.testing.assert_allclose(ours["og"], reference_og, atol=1e-12)
