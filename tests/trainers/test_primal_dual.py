import numpy as np
import pytest
import torch

from tests.conftest import EXACT
from torchrl_cmdp.algorithms import dirichlet_initial_policies, get_algorithm
from torchrl_cmdp.envs import gridworld_model
from torchrl_cmdp.estimators import EstimatorConfig
from torchrl_cmdp.exact import InfeasibleConstraintError, dual_bound, solve_cmdp
from torchrl_cmdp.trainers import TabularPrimalDualTrainer, run_tabular_sweep
from torchrl_cmdp.trainers.sweep import expand_grid

MODEL = gridworld_model(0.9)


# --------------------------------------------------------------------- an independent numpy re-implementation
def _evaluate(model, pi):
    P, r, c, rho, g = (
        model.P.numpy(),
        model.reward.numpy(),
        model.cost.numpy()[..., 0],
        model.rho.numpy(),
        model.gamma,
    )
    P_pi = np.einsum("sa,sat->st", pi, P)
    out = []
    for x in (r, c):
        v = np.linalg.solve(np.eye(len(P)) - g * P_pi, (pi * x).sum(1))
        q = x + g * P @ v
        out.append((q, q - v[:, None], rho @ v))
    return out


def _softmax(x):
    e = np.exp(x - x.max(1, keepdims=True))
    return e / e.sum(1, keepdims=True)


def _seed_code(algorithm, run, T, model=MODEL):
    """The reference code's loops (docs/reference.md §5), written in numpy from the spec, one run at a time."""
    j_star, b = solve_cmdp(model).value, model.constraints[0].threshold
    lam_max = 2 * dual_bound(model).item()
    rho = model.rho.numpy()[:, None]
    pi0 = np.random.RandomState(run).dirichlet(np.ones(4), size=25)
    theta, pi, lam = np.zeros((25, 4)), pi0.copy(), 1.0
    kt = dict(sum_g=np.zeros((25, 4)), wealth=np.ones((25, 4)), w=np.ones((25, 4)))
    coin = dict(L=0.0, G=0.0, theta=0.0)
    og, cv, lams = [], [], []
    for t in range(T):
        if algorithm == "smdpo":
            pi = _softmax(theta)
        (q_r, a_r, j_r), (q_c, a_c, j_c) = _evaluate(model, pi)
        og.append(j_star - j_r)
        cv.append(b - j_c)
        lams.append(lam)
        q_l, a_l = q_r + lam * q_c, a_r + lam * a_c
        if algorithm == "cbp":
            g = -(j_c - b)
            coin["L"], coin["G"], coin["theta"] = (
                max(coin["L"], abs(g)),
                coin["G"] + abs(g),
                coin["theta"] + g,
            )
            beta = coin["theta"] / (coin["L"] * max(coin["G"] + coin["L"], 100.0 * coin["L"]))
            lam = float(np.clip(1.0 + beta * coin["L"], 0, lam_max))
            g_pol = q_l / ((1 + lam_max) / (1 - 0.9))
            g_tilde = g_pol - (g_pol * pi).sum(1, keepdims=True)
            g_tilde = np.where(kt["w"] <= 0, np.maximum(g_tilde, 0), g_tilde)
            kt["sum_g"] += g_tilde
            kt["wealth"] += g_tilde * kt["w"]
            kt["w"] = kt["sum_g"] * kt["wealth"] / (t + 1)
            p_hat = pi0 * np.maximum(kt["w"], 0)
            norm = p_hat.sum(1, keepdims=True)
            pi = np.where(norm > 0, p_hat / np.where(norm > 0, norm, 1), pi0)
            continue
        lam = float(np.clip(lam - 0.01 * (j_c - b), 0, lam_max))
        if algorithm == "gda":
            pi = pi * np.exp(0.1 * q_l)
            pi /= pi.sum(1, keepdims=True)
        else:
            pt, omega = pi, theta.copy()
            for _ in range(10):
                omega = omega + 1.0 * (rho * pt * a_l - 1 / 10.0 * rho * (_softmax(omega) - pt))
            theta = omega
    return np.array(og), np.array(cv), np.array(lams)


@pytest.mark.parametrize("algorithm", ["smdpo", "gda", "cbp"])
def test_runs_follow_the_seed_codes_trajectories(algorithm):
    T = 60
    result = run_tabular_sweep(MODEL, algorithm, seeds=[1, 2, 3], iterations=T, progress=False, **EXACT)
    table = result.table
    for run in (1, 2, 3):
        rows = table.where(table["seed"] == run)
        og, cv, lam = _seed_code(algorithm, run, T)
        np.testing.assert_allclose(rows["og"][:T], og, atol=1e-10)
        np.testing.assert_allclose(rows["cv"][:T], cv, atol=1e-10)
        np.testing.assert_allclose(rows["lam"][:T], lam, atol=1e-10)


def test_hand_derived_values_of_the_first_iterations():
    table = run_tabular_sweep(MODEL, "smdpo", seeds=[1], iterations=2, progress=False, **EXACT).table
    # iteration 0: the uniform policy (θ₀ = 0)
    assert table["og"][0] == pytest.approx(1.3816, abs=5e-5)
    assert table["cv"][0] == pytest.approx(1.2915, abs=5e-5)
    assert table["lam"][0] == 1.0
    # iteration 1: λ₁ = clip(1 − 0.01 (J_c − b), 0, 2U) = 1 + 0.01 · CV₀
    assert table["lam"][1] == pytest.approx(1 + 0.01 * table["cv"][0], abs=1e-15)


def test_dirichlet_initial_policies_are_numpys():
    pi = dirichlet_initial_policies([1, 4], 25, 4)
    np.testing.assert_array_equal(pi[1].numpy(), np.random.RandomState(4).dirichlet(np.ones(4), size=25))
    table = run_tabular_sweep(MODEL, "gda", seeds=[4], iterations=1, progress=False, **EXACT).table
    (_, _, j_r), _ = _evaluate(MODEL, pi[1].numpy())
    assert table["j_r"][0] == pytest.approx(j_r, abs=1e-13)


@pytest.mark.parametrize("algorithm", ["smdpo", "gda", "cbp"])
def test_table1_defaults_converge_for_every_seed(algorithm):
    table = run_tabular_sweep(MODEL, algorithm, iterations=1500, progress=False, seeds=[1, 2, 3, 4, 5], **EXACT).table
    assert len(table) == 5 * 1501
    last = table.where(table["iteration"] > 1400)
    for seed in range(1, 6):
        rows = last.where(last["seed"] == seed)
        assert len(rows) == 100
        assert abs(rows["og"].mean()) < 0.1, (seed, rows["og"].mean())
        assert rows["cv"].mean() < 0.15, (seed, rows["cv"].mean())


def test_batched_grid_gives_the_same_numbers_as_single_runs():
    grid = {"eta": [1.0, 10.0], "inner_steps": [1, 10], "dual.lr": [0.01, 0.1]}
    batched = run_tabular_sweep(MODEL, "smdpo", seeds=[1, 2], iterations=100, grid=grid, progress=False, **EXACT)
    assert len(batched.configs) == 8 and len(batched.table) == 8 * 2 * 101
    for i, config in enumerate(batched.configs):
        hp = {k: config[k] for k in grid}
        single = run_tabular_sweep(
            MODEL, "smdpo", seeds=[1, 2], iterations=100, hyperparameters=hp, progress=False, **EXACT
        )
        mask = np.ones(len(batched.table), dtype=bool)
        for k, v in hp.items():
            mask &= batched.table[k] == v
        rows = batched.table.where(mask)
        for col in ("og", "cv", "lam", "j_r", "j_c"):
            np.testing.assert_allclose(rows[col].astype(float), single.table[col].astype(float), atol=1e-12)
        assert torch.allclose(batched.final_probs[i], single.final_probs[0], atol=1e-12)


def test_gda_and_cbp_grids_batch_their_step_sizes():
    # a nested section's axis by its dotted name or nested: one axis, one name in the table
    defaults = get_algorithm("cbp").defaults()
    dotted = expand_grid(defaults, {"dual.alpha": [5.0, 100.0]})
    assert expand_grid(defaults, {"dual": {"alpha": [5.0, 100.0]}}) == dotted
    assert [c["dual.alpha"] for c in dotted] == [5.0, 100.0] and dotted[0]["dual.faithful"] is True
    for algorithm, grid in (("gda", {"actor_optimizer.lr": [0.1, 1.0]}), ("cbp", {"dual.alpha": [5.0, 100.0]})):
        batched = run_tabular_sweep(MODEL, algorithm, seeds=[3], iterations=50, grid=grid, progress=False, **EXACT)
        ((key, values),) = grid.items()
        for v in values:
            single = run_tabular_sweep(
                MODEL, algorithm, seeds=[3], iterations=50, hyperparameters={key: v}, progress=False, **EXACT
            )
            rows = batched.table.where(batched.table[key] == v)
            np.testing.assert_allclose(rows["og"].astype(float), single.table["og"], atol=1e-12)


def test_same_seed_same_numbers():
    a = run_tabular_sweep(MODEL, "cbp", seeds=[2, 5], iterations=200, progress=False, **EXACT).table
    b = run_tabular_sweep(MODEL, "cbp", seeds=[2, 5], iterations=200, progress=False, **EXACT).table
    for col in a.names:
        assert np.array_equal(a[col], b[col]), col


def test_multiple_constraints_write_one_column_per_constraint():
    model = gridworld_model(0.9, extra_constraints=True)
    table = run_tabular_sweep(model, "gda", seeds=[1], iterations=5, progress=False, **EXACT).table
    assert {"cv_0", "cv_1", "cv_2", "lam_0", "lam_1", "lam_2", "j_c_0"} <= set(table.names)
    assert "cv" not in table


def test_occupancy_weighting_and_next_multiplier_options_run():
    base = run_tabular_sweep(MODEL, "smdpo", seeds=[1], iterations=30, progress=False, **EXACT).table
    occ = run_tabular_sweep(
        MODEL,
        "smdpo",
        seeds=[1],
        iterations=30,
        progress=False,
        hyperparameters={"state_weighting": "occupancy"},
        **EXACT,
    ).table
    nxt = run_tabular_sweep(
        MODEL,
        "smdpo",
        seeds=[1],
        iterations=30,
        progress=False,
        multiplier_timing="next",
        estimator=EstimatorConfig("exact"),
        max_multiplier=None,
        initial_multiplier=1.0,
    ).table
    assert base["og"][0] == occ["og"][0] == nxt["og"][0]
    assert not np.allclose(base["og"][1:], occ["og"][1:])
    assert not np.allclose(base["og"][1:], nxt["og"][1:])  # π₁ already used λ₁


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(algorithm="ppo"), r"unknown algorithm 'ppo'; choose one of \['cbp', 'cpo', 'crpo', 'cup', 'focops',"),
        (dict(algorithm="ppo_lag"), r"algorithm 'ppo_lag' has no tabular form; the tabular ones: smdpo, gda, cbp"),
        (
            dict(hyperparameters={"actor_optimizer": {"lr": -1.0}}),
            r"actor_optimizer.lr \(alpha_pi\) must be in \(0.0, inf\), got \[-1.0\]",
        ),
        (dict(hyperparameters={"polcy_lr": 1.0}), r"unknown hyperparameter\(s\) \['polcy_lr'\]"),
        (dict(hyperparameters={"dual.momentum": 0.9}), r"dual takes exactly \['lr'\] here, got \['lr', 'momentum'\]"),
        (dict(grid={"dual.lr": [0.1, -0.5]}), r"dual.lr \(alpha_lambda\) must be in"),
        (dict(grid={"dual.lrr": [0.1]}), r"unknown grid axis \['dual.lrr'\]; accepted: \['actor_optimizer.lr', 'dual"),
        (dict(grid={"eta": []}), "grid.eta must be a non-empty list"),
        (dict(iterations=0), "iterations must be an integer >= 1"),
        (dict(seeds=[]), "seeds must be a non-empty list"),
    ],
)
def test_invalid_input_fails_before_any_work(monkeypatch, kwargs, match):
    calls = []
    monkeypatch.setattr(TabularPrimalDualTrainer, "estimate", lambda self, *a, **k: calls.append(1))
    settings = dict(seeds=[1, 2, 3, 4, 5], iterations=1500, **EXACT)
    kwargs = {"algorithm": "smdpo", **settings, **kwargs}
    with pytest.raises(ValueError, match=match):
        run_tabular_sweep(MODEL, kwargs.pop("algorithm"), progress=False, **kwargs)
    assert calls == []


def test_a_bad_structural_value_in_a_later_group_fails_before_the_first_group_runs(monkeypatch):
    calls = []
    monkeypatch.setattr(TabularPrimalDualTrainer, "estimate", lambda self, *a, **k: calls.append(1))
    with pytest.raises(ValueError, match="inner_steps"):
        run_tabular_sweep(
            MODEL,
            "smdpo",
            grid={"inner_steps": [10, 0]},
            progress=False,
            seeds=[1, 2, 3, 4, 5],
            iterations=1500,
            **EXACT,
        )
    assert calls == []


def test_infeasible_threshold_fails_before_any_work():
    with pytest.raises(InfeasibleConstraintError, match="no policy satisfies"):
        run_tabular_sweep(
            gridworld_model(0.9, threshold=2.6), "gda", progress=False, seeds=[1, 2, 3, 4, 5], iterations=1500, **EXACT
        )


def test_a_diverging_configuration_never_costs_the_healthy_ones():
    # issue #11.1: actor_optimizer.lr = 1e308 overflows GDA; the lr = 0.1 entries must run to the end, unchanged
    mixed = run_tabular_sweep(
        MODEL, "gda", seeds=[1, 2], iterations=30, progress=False, grid={"actor_optimizer.lr": [0.1, 1e308]}, **EXACT
    )
    alone = run_tabular_sweep(
        MODEL, "gda", seeds=[1, 2], iterations=30, progress=False, grid={"actor_optimizer.lr": [0.1]}, **EXACT
    )
    lr = mixed.table["actor_optimizer.lr"].astype(float)
    healthy = mixed.table.where(lr == 0.1)
    assert len(healthy) == len(alone.table) == 2 * 31
    for name in ("og", "cv", "lam", "iteration", "seed"):
        np.testing.assert_array_equal(healthy[name], alone.table[name])
    huge = {"actor_optimizer.lr": 1e308}
    assert [(d["config"], d["seed"]) for d in mixed.diverged] == [(huge, 1), (huge, 2)]
    bad = mixed.table.where(lr == 1e308)
    for d in mixed.diverged:  # its rows end before the iteration it diverged at, and every kept value is finite
        rows = bad.where(bad["seed"] == d["seed"])
        assert 0 < d["iteration"] <= 30 and rows["iteration"].max() == d["iteration"] - 1
    assert np.isfinite(bad["og"].astype(float)).all()


@pytest.mark.parametrize("algorithm", ["smdpo", "gda", "cbp"])
def test_renamed_update_keys_reach_the_trainer(algorithm):
    # issue #12: update.set_keys(q_value="lagrangian_q") used to break the trainer
    from torchrl_cmdp.algorithms import build_tabular_algorithm
    from torchrl_cmdp.estimators import ExactEstimator

    def run(rename_update: dict, rename_trainer: dict):
        parts = build_tabular_algorithm(algorithm, MODEL, [1, 2], 2 * dual_bound(MODEL))
        parts.policy_update.set_keys(**rename_update)
        trainer = TabularPrimalDualTrainer(
            MODEL, parts.policy, parts.policy_update, parts.multiplier, ExactEstimator(MODEL),
            solve_cmdp(MODEL).value, progress=False,
        )  # fmt: skip
        trainer.set_keys(**rename_trainer)
        return trainer.train(8)["optimality_gap"], parts.policy_update.tensor_keys

    plain, _ = run({}, {})
    fields = list(
        build_tabular_algorithm(algorithm, MODEL, [1], 2 * dual_bound(MODEL)).policy_update.tensor_keys.__dict__
    )
    renamed, keys = run({fields[0]: "renamed_first"}, {fields[-1]: "renamed_last"})
    assert getattr(keys, fields[-1]) == "renamed_last"
    assert getattr(keys, fields[0]) == ("renamed_first" if len(fields) > 1 else "renamed_last")
    torch.testing.assert_close(renamed, plain, rtol=0, atol=0)
