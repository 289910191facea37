import sys
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from bench_safe_velocity import settings  # noqa: E402
from profile_safe_velocity import _code, _parts  # noqa: E402


def outer() -> None: ...


def inner() -> None: ...


def never_called() -> None: ...


def test_profile_parts_subtract_the_parts_inside_and_leave_the_rest_as_other():
    # cProfile's stats: key → (primitive calls, calls, own time, cumulative time, callers)
    stats = SimpleNamespace(stats={_code(outer): (1, 1, 0.5, 3.0, {}), _code(inner): (2, 2, 2.0, 2.0, {})})
    parts = {"outer": (outer, ("inner",)), "inner": (inner, ()), "absent": (never_called, ())}
    assert _parts(stats, parts, total=4.0) == [("outer", 1.0), ("inner", 2.0), ("absent", 0.0), ("other", 1.0)]


def test_the_committed_velocity_table_is_tidy_with_one_row_per_seed_and_iteration():
    import csv

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "safe_velocity.csv"
    with open(path) as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames[:6] == ["task", "algorithm", "seed", "frames", "episode_return", "episode_cost_0"]
    keys = [(r["task"], r["algorithm"], r["seed"], r["frames"]) for r in rows]
    assert len(keys) == len(set(keys))
    tasks = {"halfcheetah_velocity", "hopper_velocity", "walker2d_velocity", "ant_velocity"}
    presets = {"smdpo", "gda", "cbp", "ppo_lag", "ppo_pid", "crpo", "cpo"}
    finished = {(t, a) for t, a, s, frames in keys if int(frames) == 1_000_000}
    assert {(t, a) for t in tasks for a in presets} <= finished  # every cell of the table reached 10⁶ steps


def test_a_cell_takes_the_task_settings_and_a_variant_replaces_them_key_by_key():
    assert settings("ant_velocity", "smdpo") == ("smdpo", ["checkpoint_every=5", "network.init_std=0.25"])
    assert settings("ant_velocity", "smdpo_init_std_1") == ("smdpo", ["checkpoint_every=5", "network.init_std=1.0"])
    assert settings("halfcheetah_velocity", "smdpo") == ("smdpo", ["checkpoint_every=5"])
    preset, overrides = settings("walker2d_velocity", "cpo_per_step_horizon")
    assert preset == "cpo" and overrides[-1] == "algorithm.actor_optimizer.cost_horizon=per_step"
    assert "algorithm.minibatch_size=100" in overrides and not any("init_std" in o for o in overrides)


def test_the_committed_evaluations_name_a_final_and_a_feasible_best_policy_per_seed():
    """``safe_velocity_eval.csv``: each re-run HalfCheetah cell has, per seed, its final policy's and its best
    feasible policy's 10 deterministic episodes; here every seed had a feasible evaluation, so every best policy's
    mean cost is within the budget, and a best policy's return is at least the final one's where both are feasible."""
    import csv

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "safe_velocity_eval.csv"
    with open(path) as f:
        rows = list(csv.DictReader(f))
    by = {(r["algorithm"], r["seed"], r["policy"]): r for r in rows if r["task"] == "halfcheetah_velocity"}
    presets = {"smdpo", "gda", "cbp", "ppo_lag", "ppo_pid", "crpo", "cpo", "focops", "cup"}
    assert {(a, s) for a, s, _ in by} == {(a, s) for a in presets for s in ("1", "2", "3")}
    for (algorithm, seed, policy), row in by.items():
        assert int(row["episodes"]) == 10 and 0.0 <= float(row["within_budget"]) <= 1.0
        if policy == "best_feasible":
            assert float(row["eval_cost_0"]) <= 25.0
            final = by[algorithm, seed, "final"]
            if float(final["eval_cost_0"]) <= 25.0:
                assert float(row["eval_return"]) >= float(final["eval_return"])


def test_an_off_policy_cell_at_another_update_to_data_ratio_has_its_own_folder_and_runs_that_ratio():
    """``--utd-ratio 0.25``: the cell ``<preset>_utd0.25`` composes a recipe config taking 250 gradient steps per
    1000-step iteration; the default ratio keeps the preset's folder and the recipe's own setting."""
    from bench_off_policy import cell_dir, command

    from tests.conftest import compose_recipe
    from torchrl_cmdp.updates.off_policy import updates_per_batch

    def recipe_overrides(args: list[str]) -> list[str]:
        start = args.index(next(a for a in args if a.startswith("env=")))
        return [a for a in args[start:] if not a.startswith("hydra.")]

    quarter = command("halfcheetah_velocity", "sac_lag_cocob", [1, 2, 3], 1_000_000, utd_ratio=0.25)
    assert quarter[-1] == f"hydra.run.dir={cell_dir('halfcheetah_velocity', 'sac_lag_cocob', 1_000_000, 0.25)}"
    assert cell_dir("halfcheetah_velocity", "sac_lag_cocob", 1_000_000, 0.25).parent.name == "sac_lag_cocob_utd0.25"
    assert cell_dir("halfcheetah_velocity", "sac_lag_cocob", 1_000_000).parent.name == "sac_lag_cocob"
    cfg = compose_recipe("off_policy", *recipe_overrides(quarter))
    algo = cfg["algorithm"]
    assert (algo["name"], cfg["iterations"], updates_per_batch(algo["utd_ratio"], 1000)) == (
        "sac_lag_cocob",
        1000,
        250,
    )
    default = compose_recipe("off_policy", *recipe_overrides(command("ant_velocity", "sac_lag", [1], 300_000)))
    assert updates_per_batch(default["algorithm"]["utd_ratio"], 1000) == 1000


def test_the_committed_off_policy_cell_is_tidy_and_its_best_policy_is_feasible():
    """The HalfCheetah SAC-Lagrangian cell (``benchmarks/bench_off_policy.py``): one row per seed and iteration, every
    iteration after the warm-up trained (its losses finite), and each seed's best policy within the budget."""
    import csv
    import math

    from torchrl_cmdp.io.policy import read_policy

    cell = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "off_policy" / "runs"
    cell = cell / "halfcheetah_velocity" / "sac_lag" / "300000_steps"
    with open(cell / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    keys = [(r["seed"], int(r["iteration"])) for r in rows]
    assert len(keys) == len(set(keys)) == 3 * 300
    trained = [r for r in rows if int(r["iteration"]) >= 10]  # 10⁴ uniform warm-up steps: 10 iterations
    assert all(math.isfinite(float(r["loss_qvalue"])) and math.isfinite(float(r["loss_actor"])) for r in trained)
    record = read_policy(cell / "best_policy.pt")
    with open(cell / "eval.csv") as f:
        evaluations = list(csv.DictReader(f))
    for seed, iteration in zip(record["seeds"], record["iteration"], strict=True):
        costs = [
            float(r["episode_cost_0"])
            for r in evaluations
            if int(r["seed"]) == seed and int(r["iteration"]) == iteration
        ]
        assert len(costs) == 10 and sum(costs) / len(costs) <= 25.0


def test_an_off_policy_cell_is_held_to_its_return_budget_and_compute_targets():
    """``bench_off_policy.verdict``: a cell meets its targets with the final return at OmniSafe's (HalfCheetah 2834),
    its mean cost within the budget of 25 and at most 40 CPU minutes per seed; each miss is named with its size, and
    Hopper, with no return target, is held to the budget and the compute only."""
    from bench_off_policy import verdict

    assert verdict("halfcheetah_velocity", 2834.0, 25.0, 2400.0) == "met"
    assert verdict("halfcheetah_velocity", 2808.0, 0.0, 2283.0) == "missed: return by 26"
    assert verdict("walker2d_velocity", 2564.0, 3.6, 5132.0) == "missed: return by 112, compute by 46 min"
    assert verdict("hopper_velocity", 100.0, 25.9, 2000.0) == "missed: budget by 0.9"
