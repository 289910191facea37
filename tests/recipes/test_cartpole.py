import functools
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import GymEnv, RewardSum, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from tests.conftest import cartpole_run, cartpole_table, compose_recipe, linear_policy, run_recipe
from torchrl_cmdp.envs.cartpole import CartPoleCMDP, cartpole_dynamics
from torchrl_cmdp.estimators.lstdq import LSTDQEstimator
from torchrl_cmdp.modules import ReplayedPolicy, gather_features
from torchrl_cmdp.transforms import PoleAngle, PositionBands, cartpole_constraints
from torchrl_cmdp.transforms.tile_coding import TileCoder, TileCoding

pytestmark = pytest.mark.slow  # end-to-end recipe runs (CI runs them: pytest -m 'not slow' skips them)


def test_dynamics_and_termination_equal_gymnasium():
    env = gym.make("CartPole-v1").unwrapped
    rng = np.random.RandomState(0)
    for episode in range(20):
        env.reset(seed=episode)
        free = torch.tensor(env.state, dtype=torch.float64)  # our trajectory, never re-synchronised
        for _ in range(500):
            action = int(rng.randint(2))
            before = torch.tensor(env.state, dtype=torch.float64)
            _, _, terminated, _, _ = env.step(action)
            # one step from gymnasium's state: equal to the last bit or one ulp (libm rounding)
            assert np.allclose(cartpole_dynamics(before, torch.tensor(action)).numpy(), env.state, rtol=0, atol=1e-15)
            free = cartpole_dynamics(free, torch.tensor(action))
            assert np.allclose(free.numpy(), env.state, rtol=0, atol=1e-12)
            x, theta = free[0].item(), free[2].item()
            assert terminated == (abs(x) > 2.4 or abs(theta) > 12 * 2 * math.pi / 360)
            if terminated:
                break


def test_env_specs_start_distribution_termination_and_horizon():
    for bs in [(), (3,), (2, 4)]:
        check_env_specs(CartPoleCMDP(batch_size=bs, seed=0))
    start = CartPoleCMDP(batch_size=(5000,), seed=1).reset()["observation"]
    assert start.abs().max() <= 0.05 and start.abs().max() > 0.049
    env = CartPoleCMDP(batch_size=(4,), seed=2, max_episode_steps=5)
    td = env.rollout(5, break_when_any_done=False)
    done, trunc, term = td["next", "done"][..., 0], td["next", "truncated"][..., 0], td["next", "terminated"][..., 0]
    assert trunc[:, 4].all() and not trunc[:, :4].any() and not term.any() and torch.equal(done, trunc)
    always_right = CartPoleCMDP(batch_size=(2,), seed=3)
    td = always_right.reset()
    for _ in range(100):
        td["action"] = torch.ones(2, dtype=torch.long)
        td = always_right.step(td)
        if td["next", "terminated"].all():
            break
        td = td["next"]
    obs = td["next", "observation"]
    assert ((obs[:, 0].abs() > 2.4) | (obs[:, 2].abs() > 12 * math.pi / 180)).all()


@pytest.mark.parametrize("form", ["utility", "cost"])
def test_constraint_values_on_known_states(form):
    transform = cartpole_constraints(form=form)
    xs = [-2.4, -2.3, -2.2, -2.19, -1.3, -1.2, -1.1, -1.09, 0.0, 1.1, 1.3, 1.31, 2.2, 2.4]
    in_band = [1, 1, 1, 0, 1, 1, 1, 0, 0, 1, 1, 0, 1, 1]
    deg = math.radians
    thetas = [0.0, deg(4.0), -deg(4.0), deg(4.0) + 1e-9, -deg(4.0) - 1e-9, deg(11.0)]
    within = [1, 1, 1, 0, 0, 0]
    obs = torch.zeros(len(xs) + len(thetas), 4, dtype=torch.float64)
    obs[: len(xs), 0] = torch.tensor(xs, dtype=torch.float64)
    obs[len(xs) :, 2] = torch.tensor(thetas, dtype=torch.float64)
    step = TensorDict(observation=obs, batch_size=obs.shape[:1])
    costs = transform.costs(step, step)
    position = torch.tensor(in_band + [0] * len(thetas), dtype=torch.float32)
    angle = torch.tensor([1] * len(xs) + within, dtype=torch.float32)
    if form == "utility":
        assert torch.equal(costs[:, 0], 1 - position) and torch.equal(costs[:, 1], angle)
        assert transform.constraints.thresholds().tolist() == [79.0, 80.0]
    else:
        assert torch.equal(costs[:, 0], position) and torch.equal(costs[:, 1], 1 - angle)
        assert [c.sense for c in transform.constraints] == ["cost", "cost"]


def _gym_with_constraints():
    return TransformedEnv(GymEnv("CartPole-v1"), cartpole_constraints())


def test_constraint_transform_on_torch_and_gym_envs_with_reward_sum_and_batching():
    for base in (CartPoleCMDP(batch_size=(3,), seed=0), GymEnv("CartPole-v1")):
        env = TransformedEnv(base, cartpole_constraints())
        env.append_transform(RewardSum())
        check_env_specs(env)
        td = env.rollout(30, break_when_any_done=False)
        assert td["next", "cost"].shape[-1] == 2 and "episode_cost" in td["next"].keys()
        assert env.reward_spec["cost"].shape[-1] == 2
    check_env_specs(SerialEnv(2, functools.partial(_gym_with_constraints)))
    check_env_specs(TransformedEnv(SerialEnv(2, functools.partial(GymEnv, "CartPole-v1")), cartpole_constraints()))
    tiles = TransformedEnv(CartPoleCMDP(batch_size=(2,), seed=0), TileCoding())
    check_env_specs(tiles)
    assert tiles.reset()["tile_indices"].shape == (2, 2, 8)


def test_bad_constraint_input_is_rejected():
    with pytest.raises(ValueError, match=r"unknown CartPole constraint\(s\) \['speed'\]"):
        cartpole_constraints(names=["position", "speed"])
    with pytest.raises(ValueError, match="every band needs low <= high"):
        PositionBands(79.0, bands=[(1.3, 1.1)])
    with pytest.raises(ValueError, match="max_degrees must be in"):
        PoleAngle(80.0, max_degrees=-1.0)
    with pytest.raises(ValueError, match="sense must be one of"):
        PoleAngle(80.0, sense="budget")
    with pytest.raises(ValueError, match="trajectories must be an integer >= 1"):
        cartpole_run("gda", [1], trajectories=0)
    with pytest.raises(ValueError, match="unknown algorithm 'ppo'"):
        cartpole_run("ppo", [1])


def test_tile_coder_features():
    coder = TileCoder()
    g = torch.Generator().manual_seed(0)
    obs = (torch.rand(2000, 4, generator=g, dtype=torch.float64) - 0.5) * torch.tensor([4.8, 4, 0.4, 4])
    idx = coder(obs)  # [N, A, 8]
    assert idx.shape == (2000, 2, 8) and idx.min() >= 0 and idx.max() < 4096
    assert (idx.sort(-1).values.diff(dim=-1) > 0).all()  # 8 distinct active features per (s, a)
    assert torch.equal(coder(obs, torch.ones(2000, dtype=torch.long)), idx[:, 1])
    assert torch.equal(coder(obs.clone()), idx)
    near = coder(obs + 1e-4)
    shared = (near.unsqueeze(-1) == idx.unsqueeze(-2)).any(-1).sum(-1).float().mean()
    far = coder(obs.flip(0))
    shared_far = (far.unsqueeze(-1) == idx.unsqueeze(-2)).any(-1).sum(-1).float().mean()
    assert shared > 7.9 and shared_far < 2.0
    # the action is hashed in: the two actions of a state share (almost) no feature
    across_actions = (idx[:, 0].unsqueeze(-1) == idx[:, 1].unsqueeze(-2)).any(-1).sum(-1).float().mean()
    assert across_actions < 0.5


def test_tile_coder_equals_the_documented_hash_in_plain_integers():
    # tiles3's tilings, then Horner's rule h <- (h*M + c + S) mod P over the coordinates and the action
    M, P, S = 1_000_003, 2_147_483_629, 1 << 20
    coder = TileCoder()
    states = [[0.3, -0.2, 0.05, 1.1], [-2.39, 2.9, -0.2, -2.5], [0.0, 0.0, 0.0, 0.0]]
    widths = [9.6, 6.0, 0.5, 6.0]
    for state in states:
        q = [math.floor(s * 4 / w * 8) for s, w in zip(state, widths, strict=True)]
        for action in (0, 1):
            expected = []
            for t in range(8):
                h = 0
                for c in [(qi + t * (2 * i + 1)) // 8 for i, qi in enumerate(q)] + [action]:
                    h = (h * M + c + S) % P
                expected.append(t * 512 + (h * 2_654_435_761 % P) % 512)
            got = coder(torch.tensor([state], dtype=torch.float64), torch.tensor([action]))
            assert got.flatten().tolist() == expected


def test_tile_coder_is_deterministic_across_processes():
    code = (
        "import torch; from torchrl_cmdp.transforms.tile_coding import TileCoder; "
        "print(TileCoder()(torch.tensor([[0.3, -0.2, 0.05, 1.1]], dtype=torch.float64)).flatten().tolist())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    here = TileCoder()(torch.tensor([[0.3, -0.2, 0.05, 1.1]], dtype=torch.float64)).flatten().tolist()
    assert out.strip() == str(here)


def _synthetic(n_features=40, n_samples=3000, seed=0, gamma=0.9):
    g = torch.Generator().manual_seed(seed)
    w_true = torch.randn(n_features, 3, generator=g, dtype=torch.float64)
    phi = torch.stack([torch.randperm(n_features, generator=g)[:4] for _ in range(n_samples)])
    phi_next = torch.stack([torch.randperm(n_features, generator=g)[:4] for _ in range(n_samples)])
    q = lambda f: w_true[f].sum(-2)  # noqa: E731
    signals = q(phi) - gamma * q(phi_next)  # Q = r + γ Q' exactly on every sample
    return w_true, phi, phi_next, signals


def _td(phi, phi_next, signals):
    from tensordict import TensorDict

    return TensorDict(
        features=phi.unsqueeze(0),
        next_features=phi_next.unsqueeze(0),
        next=TensorDict(reward=signals[None, :, :1], cost=signals[None, :, 1:], batch_size=[1, len(phi)]),
        mask=torch.ones(1, len(phi), dtype=torch.bool),
        batch_size=[1, len(phi)],
    )


def test_lstdq_recovers_the_true_weights():
    w_true, phi, phi_next, signals = _synthetic()
    w = LSTDQEstimator(40, gamma=0.9)(_td(phi, phi_next, signals))["weights"][0]
    assert torch.allclose(w, w_true, atol=1e-8)
    ridge = LSTDQEstimator(40, gamma=0.9, ridge=1e-6)(_td(phi, phi_next, signals))["weights"][0]
    assert torch.allclose(ridge, w_true, atol=1e-4)


def test_lstdq_is_minimum_norm_when_rank_deficient():
    w_true, phi, phi_next, signals = _synthetic()

    # features 40 and 41 always fire together with feature 0: only their sum with w_0 is identified
    def dup(f):
        extra = torch.where((f == 0).any(-1, keepdim=True), torch.tensor([40, 41]), torch.tensor([42, 43]))
        return torch.cat([f, extra], -1)

    w = LSTDQEstimator(44, gamma=0.9, rcond=1e-10)(_td(dup(phi), dup(phi_next), signals))["weights"][0]
    # the solution reproduces every Q value and splits feature 0's weight equally over its three copies
    q = lambda weights, f: weights[f].sum(-2)  # noqa: E731
    assert torch.allclose(q(w, dup(phi)), q(w_true, phi), atol=1e-8)
    assert torch.allclose(w[0], w[40], atol=1e-8) and torch.allclose(w[0], w[41], atol=1e-8)
    # and it is the pseudo-inverse (minimum-norm) solution of the full system
    A = torch.zeros(44, 44, dtype=torch.float64)
    b = torch.zeros(44, 3, dtype=torch.float64)
    for f, g, x in zip(dup(phi), dup(phi_next), signals, strict=True):
        e, e2 = torch.zeros(44, dtype=torch.float64), torch.zeros(44, dtype=torch.float64)
        e[f], e2[g] = 1.0, 1.0
        A += torch.outer(e, e - 0.9 * e2)
        b += torch.outer(e, x)
    assert torch.linalg.matrix_rank(A) < 44
    assert torch.allclose(w, torch.linalg.pinv(A, rtol=1e-10) @ b, atol=1e-8)


def test_replayed_npg_policy_matches_the_multiplicative_updates():
    from torchrl_cmdp.constraints import Constraint, ConstraintSet

    cons = ConstraintSet([Constraint(1.0, "utility")])
    policy = ReplayedPolicy(1, 10, 2, cons, "npg", lr=0.5, entropy=0.0)
    idx = torch.tensor([[[[0, 1], [2, 3]]]])  # one state: action 0 → features {0, 1}, action 1 → {2, 3}
    pi = np.array([0.5, 0.5])
    for k in range(3):
        w = torch.randn(1, 10, 2, dtype=torch.float64)
        lam = torch.tensor([[0.5 * k]], dtype=torch.float64)
        policy.append_(w, lam)
        q = np.array([w[0, 0] + w[0, 1], w[0, 2] + w[0, 3]])  # [A, 1+K]
        q_l = q[:, 0] + lam.item() * q[:, 1]
        pi = pi * np.exp(0.5 * q_l)
        pi /= pi.sum()
    np.testing.assert_allclose(policy(idx).exp()[0, 0].numpy(), pi, atol=1e-12)


def test_replayed_kt_policy_matches_the_tabular_kt_update():
    from tensordict import TensorDict

    from torchrl_cmdp.constraints import Constraint, ConstraintSet
    from torchrl_cmdp.modules import TabularSoftmaxPolicy
    from torchrl_cmdp.updates import KTPolicyUpdate

    cons = ConstraintSet([Constraint(1.0, "utility")])
    replayed = ReplayedPolicy(1, 4, 2, cons, "kt", gradient_bound=3.0, entropy=0.0)
    tabular = TabularSoftmaxPolicy.uniform((1,), 1, 2)
    update = KTPolicyUpdate(tabular, gradient_bound=3.0)
    idx = torch.tensor([[[[0], [1]]]])
    g = torch.Generator().manual_seed(1)
    for _ in range(4):
        w = torch.rand(1, 4, 2, generator=g, dtype=torch.float64)
        lam = torch.rand(1, 1, generator=g, dtype=torch.float64)
        q = (w[0, :2, 0] + lam[0, 0] * w[0, :2, 1]).view(1, 1, 2)
        update(TensorDict(probs=tabular.probs(), q_value=q, batch_size=[1]))
        replayed.append_(w, lam)
        assert torch.allclose(replayed(idx).exp()[0, 0], tabular.probs()[0, 0], atol=1e-12)


@pytest.mark.parametrize("algorithm", ["smdpo", "gda", "cbp"])
def test_short_cartpole_runs(algorithm):
    table = cartpole_table(cartpole_run(algorithm, [1, 2], trajectories=10), 6)
    assert len(table) == 12 and {"return", "cv_0", "cv_1", "lam_0", "lam_1", "episode_length"} <= set(table.names)
    assert (table["return"] > 0).all() and (table["return"] <= (1 - 0.99**200) / 0.01 + 1e-9).all()
    assert ((table["lam_0"] >= 0) & (table["lam_0"] <= 140)).all()
    first, last = table["iteration"] == 0, table["iteration"] == 5
    if algorithm == "smdpo":
        assert table["return"][last].mean() > table["return"][first].mean() + 10
    # same seed, same numbers: test_fault_tolerance (straight vs killed and resumed runs; a seed in any batch)


def test_smdpo_initial_policy_scale():
    from torchrl_cmdp.modules import LinearSoftmaxPolicy

    seeded = LinearSoftmaxPolicy.normal([3, 4], 100)
    assert torch.equal(
        seeded.weights[0], torch.randn(100, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    )
    assert torch.equal(LinearSoftmaxPolicy.normal([3], 100, std=0.5).weights, 0.5 * seeded.weights[:1])
    uniform = cartpole_run("smdpo", [1], 5, {"init_std": 0.0})
    assert not linear_policy(uniform).weights.any()
    with pytest.raises(ValueError, match=r"init_std must be in \[0.0, inf\), got \[-1.0\]"):
        cartpole_run("smdpo", [1], 5, {"init_std": -1.0})


@pytest.mark.parametrize(
    ("algorithm", "overrides", "iterations"), [("gda", {}, 16), ("cbp", {}, 10), ("smdpo", {"init_std": 0.0}, 12)]
)
def test_shortened_table_3_runs_reach_the_level(algorithm, overrides, iterations):
    # the end-to-end check (return >= 75 of 86.6, both CVs <= 0; full length in benchmarks/bench_cartpole.py)
    # shortened: GDA and CBP get there within 16 and 10 iterations; sMDPO's return does, its angle CV later
    table = cartpole_table(cartpole_run(algorithm, [1, 2, 3, 4, 5], 50, overrides), iterations)
    end = table.where(table["iteration"] >= iterations - 3)
    assert end["return"].mean() >= 75
    if algorithm != "smdpo":
        assert end["cv_0"].mean() <= 0 and end["cv_1"].mean() <= 0


def test_cartpole_recipe_writes_metrics_and_figure(tmp_path):
    from torchrl_cmdp.io import Table

    out = tmp_path / "run"
    overrides = ("algorithm=cbp", "iterations=3", "trajectories=4", "seeds=[1,2]", f"hydra.run.dir={out}")
    proc = run_recipe("cartpole", *overrides, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = Table.read_csv(out / "metrics.csv")
    assert table.names[:3] == ["algorithm", "seed", "iteration"] and len(table) == 6
    columns = {"return", "cv_0", "cv_1", "lam_0", "lam_1", "episode_length", "dual.alpha", "trajectories"}
    assert columns <= set(table.names)
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / "policy.pt").is_file()
    bad = run_recipe("cartpole", "trajectories=0", f"hydra.run.dir={tmp_path / 'bad'}", cwd=tmp_path)
    assert bad.returncode != 0 and "trajectories must be an integer >= 1, got 0" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_tile_coding_is_configurable_and_checked(tmp_path):
    from cartpole import experiment as cartpole_experiment

    from reproduction.runs import ConfigError
    from torchrl_cmdp.io import Table

    base = ("algorithm=gda", "iterations=2", "trajectories=2", "seeds=[1]", "progress=false", "figure=false")
    with pytest.raises(ConfigError, match=r"table_size \(100\) must be a multiple of n_tilings \(8\)"):
        cartpole_experiment(compose_recipe("cartpole", *base, "tile_coding.table_size=100"), tmp_path / "bad")
    with pytest.raises(ConfigError, match=r"tiles must be an integer >= 1, got 0"):
        cartpole_experiment(compose_recipe("cartpole", *base, "tile_coding.tiles=0"), tmp_path / "bad")
    with pytest.raises(ConfigError, match=r"unknown tile_coding key\(s\) \['tilings'\]; accepted: n_tilings"):
        cartpole_experiment(compose_recipe("cartpole", *base, "+tile_coding.tilings=4"), tmp_path / "bad")
    assert not (tmp_path / "bad").exists()
    small = compose_recipe("cartpole", *base, "tile_coding.n_tilings=4", "tile_coding.table_size=512")
    table = cartpole_experiment(small, tmp_path)
    assert len(table) == 2 and len(Table.read_csv(tmp_path / "metrics.csv")) == 2
    actor = torch.load(tmp_path / "policy.pt", weights_only=True)["state"]["actor"]
    assert next(v for k, v in actor.items() if k.endswith("mixed_weights")).shape == (1, 512, 2)


@pytest.mark.parametrize("algorithm", ["smdpo", "gda", "cbp"])
def test_cartpole_config_defaults_are_table_3(algorithm):
    from torchrl_cmdp.algorithms import check_hyperparameters

    table_3 = {  # the paper's Table 3 (docs/reference.md §6)
        "smdpo": {"actor_optimizer": {"lr": 1.0}, "dual": {"lr": 10.0}, "inner_steps": 10, "eta": 1.0, "init_std": 1.0},
        "gda": {"actor_optimizer": {"lr": 0.001}, "dual": {"lr": 0.1}, "entropy": 5e-3},
        "cbp": {"dual": {"alpha": 50.0, "faithful": True}, "entropy": 5e-3},
    }[algorithm]
    cfg = compose_recipe("cartpole", f"algorithm={algorithm}")
    assert (
        {k: v for k, v in cfg["algorithm"].items() if k != "name"}
        == table_3
        == check_hyperparameters(algorithm, setting="cartpole")
    )


@pytest.mark.parametrize("scale", [0.1, 100.0])  # 100: the clips at log π = −25 bind, rows are replayed
def test_replayed_npg_closed_form_equals_the_step_by_step_recursion(scale):
    from torchrl_cmdp.constraints import Constraint, ConstraintSet
    from torchrl_cmdp.modules import npg_step

    cons = ConstraintSet([Constraint(1.0, "utility"), Constraint(2.0, "utility")])
    lr = torch.tensor([0.5, 0.05], dtype=torch.float64)
    policy = ReplayedPolicy(2, 30, 2, cons, "npg", lr=lr, entropy=5e-3)
    g = torch.Generator().manual_seed(3)
    idx = torch.randint(0, 30, (2, 7, 2, 4), generator=g)
    history = []
    for _ in range(12):
        w = scale * torch.randn(2, 30, 3, generator=g, dtype=torch.float64)
        lam = torch.rand(2, 2, generator=g, dtype=torch.float64)
        policy.append_(w, lam)
        history.append(cons.lagrangian(w[..., 0], w[..., 1:], lam))
    expected = torch.full((2, 7, 2), -math.log(2), dtype=torch.float64)
    for mixed in history:
        q = gather_features(mixed.unsqueeze(-1), idx)[..., 0]
        expected = npg_step(expected, q, lr, 5e-3)
    assert torch.allclose(policy(idx), expected, atol=1e-9)
    if scale > 1:
        assert (expected < -25).any()


def test_first_episode_returns_keep_the_first_episode_without_its_terminating_step():
    from torchrl_cmdp.estimators import FirstEpisodeReturns

    # one problem, two rows of H = 4: row 0 terminates at step 2 (then a new episode), row 1 is truncated at 4
    done = torch.tensor([[[False, False, True, False], [False, False, False, True]]]).unsqueeze(-1)
    terminated = torch.tensor([[[False, False, True, False], [False, False, False, False]]]).unsqueeze(-1)
    data = TensorDict(
        step_count=torch.tensor([[[0, 1, 2, 0], [0, 1, 2, 3]]]).unsqueeze(-1),
        next=TensorDict(
            reward=torch.ones(1, 2, 4, 1),
            cost=torch.tensor([[[1.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 1.0]]]).unsqueeze(-1),
            done=done,
            terminated=terminated,
            batch_size=[1, 2, 4],
        ),
        batch_size=[1, 2, 4],
    )
    out = FirstEpisodeReturns(gamma=0.5)(data)
    assert out["mask"].tolist() == [[[True, True, False, False], [True, True, True, True]]]
    # reward: row 0 1 + 0.5, row 1 1 + 0.5 + 0.25 + 0.125 → mean 1.6875; cost: row 0 1, row 1 0.5 + 0.125
    assert out["returns"].tolist() == [[1.6875, (1.0 + 0.625) / 2]]
    assert out["episode_length"].tolist() == [3.0]
