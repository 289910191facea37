import re

import numpy as np
import pytest
from gridworld import experiment as gridworld_experiment
from hydra.errors import HydraException

from reproduction.figures import main as figure_main
from reproduction.runs import ConfigError
from tests.conftest import compose_recipe, run_recipe
from torchrl_cmdp.io import Table

pytestmark = pytest.mark.slow  # end-to-end recipe runs (CI runs them: pytest -m 'not slow' skips them)


def _run(*overrides, cwd):
    return run_recipe("gridworld", *overrides, cwd=cwd)


def _cfg(*overrides):
    return compose_recipe("gridworld", *overrides, "progress=false")


def test_hydra_app_writes_a_tidy_run_directory(tmp_path):
    out = tmp_path / "run"
    proc = _run("algorithm=cbp", "iterations=20", "seeds=[1,2]", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = Table.read_csv(out / "metrics.csv")
    assert table.names[:5] == ["algorithm", "estimator", "gamma", "seed", "iteration"]
    assert {"og", "cv", "lam", "j_r", "j_c", "dual.alpha", "dual.faithful"} <= set(table.names)
    assert len(table) == 2 * 21 and set(table["seed"]) == {1, 2} and table["iteration"].max() == 20
    assert (table["algorithm"] == "cbp").all() and (table["dual.alpha"] == 100.0).all()
    assert (out / ".hydra" / "config.yaml").is_file() and (out / "policy.pt").is_file()
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "cbp: 100%" in proc.stderr  # tqdm progress


@pytest.mark.parametrize(
    "override,message",
    [
        ("algorithm=ppo", "Could not find 'algorithm/ppo'"),
        ("algorithm.actor_optimizer.lr=-1", r"actor_optimizer.lr (alpha_pi) must be in (0.0, inf), got [-1.0]"),
        ("env.gamma=1.5", "env.gamma must be a number in (0.0, 1.0), got 1.5"),
        ("env.threshold=3.0", "no strictly feasible policy"),
    ],
)
def test_bad_overrides_are_refused_with_a_clear_message_before_any_work(tmp_path, override, message):
    with pytest.raises((ConfigError, HydraException), match=re.escape(message)):
        gridworld_experiment(_cfg(override, "iterations=5"), tmp_path / "run")
    assert not (tmp_path / "run" / "metrics.csv").exists()


def test_the_app_prints_a_bad_override_as_one_line_without_a_traceback(tmp_path):
    for override, message in (("env.gamma=1.5", "env.gamma must be a number in (0.0, 1.0), got 1.5"),
                              ("algorithm=ppo", "Could not find 'algorithm/ppo'")):  # fmt: skip
        proc = _run(override, "iterations=5", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
        assert proc.returncode != 0 and message in proc.stderr and "Traceback" not in proc.stderr
        assert not (tmp_path / "run" / "metrics.csv").exists()


def test_gamma_override_picks_its_threshold_and_grid_option_batches(tmp_path):
    result = gridworld_experiment(
        _cfg(
            "env.gamma=0.8",
            "iterations=30",
            "seeds=[1,2]",
            "grid={eta:[1.0,10.0],inner_steps:[1,10]}",
            "figure=false",
        ),
        tmp_path,
    )
    table = Table.read_csv(tmp_path / "metrics.csv")
    assert len(result.configs) == 4 and len(table) == 4 * 2 * 31
    assert (table["gamma"] == 0.8).all()
    # b = 0.7 at γ = 0.8: CV = b − J_c
    np.testing.assert_allclose(table["cv"], 0.7 - table["j_c"], atol=1e-12)
    assert sorted({(e, m) for e, m in zip(table["eta"], table["inner_steps"], strict=True)}) == [
        (1.0, 1),
        (1.0, 10),
        (10.0, 1),
        (10.0, 10),
    ]


def test_unknown_hyperparameter_via_config_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="unknown hyperparameter"):
        gridworld_experiment(_cfg("+algorithm.polcy_lr=1.0", "iterations=5"), tmp_path)
    assert not (tmp_path / "metrics.csv").exists()


def test_a_failing_run_keeps_what_it_computed(tmp_path, monkeypatch):
    from torchrl_cmdp.modules.multipliers import LagrangeMultiplier

    calls, step = [], LagrangeMultiplier.step

    def failing_step(self, values):  # a fault at iteration 10 of 50
        calls.append(1)
        if len(calls) == 11:
            raise RuntimeError("injected fault")
        return step(self, values)

    monkeypatch.setattr(LagrangeMultiplier, "step", failing_step)
    with pytest.raises(RuntimeError, match="injected fault"):
        gridworld_experiment(_cfg("algorithm=gda", "iterations=50", "seeds=[1,2]", "checkpoint_every=0"), tmp_path)
    assert not (tmp_path / "metrics.csv").exists()
    partial = Table.read_csv(tmp_path / "metrics.partial.csv")
    assert len(partial) == 2 * 11 and partial["iteration"].max() == 10


def test_figure_command_turns_metrics_into_a_png(tmp_path, capsys):
    paths = []
    for algorithm in ("smdpo", "gda", "cbp"):
        for gamma in ("0.9", "0.8"):
            d = tmp_path / algorithm / gamma
            gridworld_experiment(
                _cfg(
                    f"algorithm={algorithm}",
                    f"env.gamma={gamma}",
                    "iterations=40",
                    "seeds=[1,2,3]",
                    "figure=false",
                ),
                d,
            )
            paths.append(str(d / "metrics.csv"))
    out = tmp_path / "fig1.png"
    figure_main([*paths, "--out", str(out), "--sample-every", "10"])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "wrote" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        figure_main([str(tmp_path / "missing.csv")])


TABLES_1_2 = {  # the paper's Tables 1 (model-based) and 2 (model-free, n = 3000); docs/reference.md §6
    ("smdpo", "exact"): {
        "actor_optimizer": {"lr": 1.0},
        "dual": {"lr": 0.01},
        "eta": 10.0,
        "inner_steps": 10,
        "state_weighting": "initial",
    },
    ("smdpo", "td"): {
        "actor_optimizer": {"lr": 1.0},
        "dual": {"lr": 0.1},
        "eta": 0.1,
        "inner_steps": 100,
        "state_weighting": "initial",
    },
    ("gda", "exact"): {"actor_optimizer": {"lr": 0.1}, "dual": {"lr": 0.01}},
    ("gda", "td"): {"actor_optimizer": {"lr": 0.1}, "dual": {"lr": 0.1}},
    ("cbp", "exact"): {"dual": {"alpha": 100.0, "faithful": True}, "gradient_bound_gamma": 0.9},
    ("cbp", "td"): {"dual": {"alpha": 5.0, "faithful": True}, "gradient_bound_gamma": 0.9},
}


@pytest.mark.parametrize("algorithm", ["smdpo", "gda", "cbp"])
@pytest.mark.parametrize("estimator,setting", [("exact", "model_based"), ("td", "model_free")])
def test_config_defaults_are_the_paper_tables(algorithm, estimator, setting):
    from torchrl_cmdp.algorithms import get_algorithm

    cfg = _cfg(f"algorithm={algorithm}", f"estimator={estimator}")
    hp = {k: v for k, v in cfg["algorithm"].items() if k != "name"}
    assert hp == TABLES_1_2[algorithm, estimator] == get_algorithm(algorithm).defaults(setting)


def test_model_free_run_through_hydra(tmp_path):
    out = tmp_path / "run"
    proc = _run("estimator=td", "n_samples=40", "iterations=10", "seeds=[1,2]", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = Table.read_csv(out / "metrics.csv")
    assert {"j_r_hat", "j_c_hat"} <= set(table.names)
    assert (table["estimator"] == "td").all() and (table["n_samples"] == 40).all()
    assert (table["eta"] == 0.1).all() and (table["inner_steps"] == 100).all()  # Table 2


@pytest.mark.parametrize(
    "override,message",
    [
        ("estimator=mc", "Could not find 'estimator/mc'"),
        ("n_samples=0", "n_samples must be an integer >= 1, got 0"),
        ("estimator.step_size=1.5", "step_size (TD alpha) must be in (0.0, 1.0], got [1.5]"),
    ],
)
def test_bad_model_free_overrides(tmp_path, override, message):
    with pytest.raises((ConfigError, HydraException), match=re.escape(message)):
        gridworld_experiment(_cfg("estimator=td", override, "iterations=2"), tmp_path / "run")


def test_figure_two_is_faceted_by_n_samples(tmp_path):
    paths = []
    for n in (20, 40):
        d = tmp_path / str(n)
        gridworld_experiment(
            _cfg("estimator=td", f"n_samples={n}", "iterations=10", "seeds=[1,2]", "figure=false", "algorithm=gda"), d
        )
        paths.append(str(d / "metrics.csv"))
    out = tmp_path / "fig2.png"
    figure_main([*paths, "--facet", "n_samples", "--out", str(out), "--sample-every", "5"])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        figure_main([*paths, "--facet", "nope"])


def test_the_recipes_written_out_loop_is_the_librarys(tmp_path):
    """``recipes/gridworld.py``'s ``train`` (the loop a reader copies) and ``trainers.primal_dual.iterate`` (the
    library's) run the same stages: a grid × seeds sweep through each gives the same table, bit for bit, and a
    checkpointed run through the recipe's loop resumes to it."""
    from gridworld import train

    from torchrl_cmdp.envs.gridworld import gridworld_model
    from torchrl_cmdp.estimators.config import EstimatorConfig
    from torchrl_cmdp.io.checkpoint import Checkpoints
    from torchrl_cmdp.trainers.sweep import run_tabular_sweep

    settings = dict(
        seeds=[1, 2], iterations=12, estimator=EstimatorConfig("exact"), multiplier_timing="current",
        max_multiplier=None, initial_multiplier=1.0, grid={"eta": [0.1, 1.0]}, progress=False,
    )  # fmt: skip
    model = gridworld_model(0.9)
    library = run_tabular_sweep(model, "smdpo", **settings).table
    recipe = run_tabular_sweep(model, "smdpo", **settings, loop=train).table
    assert library.names == recipe.names and len(library) == 2 * 2 * 13
    for name in library.names:
        assert np.array_equal(library[name], recipe[name]), name

    def killed_after_10(trainer, start, iterations, save, description):
        def save_then_stop(t):
            save(t)
            if t == 10:
                raise KeyboardInterrupt

        train(trainer, start, iterations, save_then_stop, description)

    with pytest.raises(KeyboardInterrupt):
        run_tabular_sweep(
            model, "smdpo", **settings, checkpoints=Checkpoints(tmp_path / "c.pt", 5), loop=killed_after_10
        )
    starts = []

    def recorded(trainer, start, *args):
        starts.append(start)
        train(trainer, start, *args)

    resumed = run_tabular_sweep(
        model, "smdpo", **settings, checkpoints=Checkpoints(tmp_path / "c.pt", 5), loop=recorded
    )
    assert starts == [10]  # from the checkpoint of iteration 10
    for name in library.names:
        assert np.array_equal(library[name], resumed.table[name]), name
