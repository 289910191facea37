"""Issue #11: one bad configuration never costs the others, every run resumable, every seed a run of its own.

Each test is one of the issue's reproductions (its number in the name) or a fault-injection check: a recipe in
a subprocess is SIGKILLed at a random iteration, resumed, and its ``metrics.csv`` equals an uninterrupted run's.
"""

from __future__ import annotations

import json
import os
import random
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from cartpole import experiment as cartpole_experiment
from gridworld import experiment as gridworld_experiment

from reproduction.runs import ConfigError
from tests.conftest import (
    ROOT,
    cartpole_run,
    cartpole_table,
    compose_recipe,
    linear_policy,
    run_recipe,
    start_recipe,
)
from torchrl_cmdp.io import Table
from torchrl_cmdp.io.store import IncompleteRunError, RunStore
from torchrl_cmdp.utils import TrainingDivergedError

pytestmark = pytest.mark.slow  # end-to-end recipe runs (CI runs them: pytest -m 'not slow' skips them)

GW = ("iterations=5", "seeds=[1]", "figure=false", "progress=false")
CP = ("iterations=2", "trajectories=2", "seeds=[1]", "figure=false", "threads=1", "progress=false")


# ------------------------------------------------------------------------------ 1–2: divergence is per entry
def test_1_a_diverging_grid_entry_leaves_the_healthy_entries_complete(tmp_path, caplog):
    out = tmp_path / "run"
    overrides = ("iterations=30", "seeds=[1,2]", "algorithm=gda", "grid={actor_optimizer.lr:[0.1,1e308]}")
    with caplog.at_level("WARNING", logger="reproduction.runs"):
        gridworld_experiment(compose_recipe("gridworld", *GW, *overrides), out)
    table = Table.read_csv(out / "metrics.csv")
    healthy = table.where(table["actor_optimizer.lr"] == 0.1)
    assert len(healthy) == 2 * 31 and healthy["iteration"].max() == 30
    marker = json.loads((out / "complete.json").read_text())
    assert {(d["seed"], d["config"]["actor_optimizer.lr"]) for d in marker["diverged"]} == {(1, 1e308), (2, 1e308)}
    assert "diverged (rows end before it)" in caplog.text


@pytest.mark.parametrize(
    "overrides",
    [
        ("estimator=td", "n_samples=5", "algorithm.actor_optimizer.lr=1e300", "algorithm.eta=1e-30"),
        ("estimator=td", "n_samples=5", "estimator.sampler=collector", "checkpoint_every=0",
         "algorithm.actor_optimizer.lr=1e300", "algorithm.eta=1e-30"),
    ],
)  # fmt: skip
def test_2_a_nan_policy_is_caught_before_sampling_and_the_iterations_are_kept(tmp_path, overrides):
    """In process (the command line's one-line form of the error: test_2_cartpole_divergence_is_isolated_per_seed)."""
    out = tmp_path / "run"
    with pytest.raises(TrainingDivergedError, match="every run diverged"):
        gridworld_experiment(compose_recipe("gridworld", *GW, "seeds=[1,2]", *overrides), out)
    table = Table.read_csv(out / "metrics.csv")
    assert len(table) > 0 and np.isfinite(table["og"]).all()


def test_2_cartpole_divergence_is_isolated_per_seed(tmp_path):
    proc = run_recipe(
        "cartpole", *CP, "iterations=3", "algorithm=gda", "algorithm.actor_optimizer.lr=1e308",
        f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode != 0 and "every run diverged" in proc.stderr and "Traceback" not in proc.stderr
    table = Table.read_csv(tmp_path / "run" / "metrics.csv")
    assert len(table) >= 1 and np.isfinite(table["return"]).all()


def test_2_cartpole_healthy_seed_unchanged_beside_a_diverging_one():
    trainer = cartpole_run("smdpo", [1, 2], 3, {"init_std": 0.0})
    with torch.no_grad():
        linear_policy(trainer).weights[1] = float("nan")
    mixed = cartpole_table(trainer, 3)
    alone = cartpole_table(cartpole_run("smdpo", [1], 3, {"init_std": 0.0}), 3)
    assert trainer.diverged_at.tolist() == [-1, 0]
    assert len(mixed) == 3 and (mixed["seed"] == 1).all()
    np.testing.assert_array_equal(mixed["return"], alone["return"])


# ------------------------------------------------------------------------------ 3: metrics before figures
def test_3_metrics_are_written_before_the_figure(tmp_path):
    out = tmp_path / "run"
    overrides = ("iterations=20", "seeds=[1,2]", "progress=false", f"hydra.run.dir={out}")
    proc = run_recipe("gridworld", *overrides, cwd=tmp_path, timeout=300, env={"MPLBACKEND": "foo"})
    assert proc.returncode != 0  # the figure fails ...
    assert len(Table.read_csv(out / "metrics.csv")) == 2 * 21  # ... but not the metrics
    assert RunStore(out).is_complete(compose_recipe("gridworld", "iterations=20", "seeds=[1,2]", "progress=false"))


# ------------------------------------------------------------------------------ 4: a multirun keeps going
def test_4_a_bad_job_in_a_multirun_does_not_stop_the_others(tmp_path):
    sweep = tmp_path / "sweep"
    proc = run_recipe("gridworld", "-m", "env.gamma=0.95,0.9,0.8", *GW, f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert proc.returncode != 0
    assert "1 job(s) of the sweep" in proc.stderr
    assert "env.gamma=0.95,iterations=5,seeds=[1]: invalid configuration: gamma=0.95" in proc.stderr
    for gamma in ("0.9", "0.8"):
        assert len(Table.read_csv(sweep / f"env.gamma={gamma},iterations=5,seeds=[1]" / "metrics.csv")) == 6


# ------------------------------------------------------------------------------ 5–6: the store
def test_5_a_directory_of_another_configuration_is_never_overwritten(tmp_path):
    first = compose_recipe("gridworld", *GW, "algorithm.eta=1.0")
    gridworld_experiment(first, tmp_path)
    before = (tmp_path / "metrics.csv").read_bytes()
    with pytest.raises(ConfigError, match=r"another configuration \(fingerprint \w+ → \w+; algorithm.eta: 1.0 → 2.0\)"):
        gridworld_experiment(compose_recipe("gridworld", *GW, "algorithm.eta=2.0"), tmp_path)
    assert (tmp_path / "metrics.csv").read_bytes() == before


def test_5_default_run_directories_are_unique_per_launch():
    dirs = set()
    from hydra import compose, initialize_config_dir

    for _ in range(3):
        with initialize_config_dir(config_dir=str(ROOT / "recipes" / "config" / "gridworld"), version_base=None):
            cfg = compose(config_name="gridworld", return_hydra_config=True)
            dirs.add(str(cfg.hydra.run.dir))
    assert len(dirs) == 3  # microseconds in the name


def test_6_a_truncated_metrics_file_is_not_complete_and_is_redone(tmp_path):
    cfg = compose_recipe("gridworld", *GW)
    gridworld_experiment(cfg, tmp_path)
    good = (tmp_path / "metrics.csv").read_bytes()
    (tmp_path / "metrics.csv").write_bytes(good[:-7])  # bytes cut out of the last row
    store = RunStore(tmp_path)
    assert not store.is_complete(cfg)
    with pytest.raises(IncompleteRunError, match="changed since it was written"):
        store.read(cfg)
    assert gridworld_experiment(cfg, tmp_path) is not None  # redone, not skipped
    assert (tmp_path / "metrics.csv").read_bytes() == good and store.read(cfg) is not None


# ------------------------------------------------------------------------------ 7: resume after SIGKILL
def _kill_midway(script: str, overrides: tuple[str, ...], out, cwd) -> None:
    """Start the recipe, SIGKILL it at a moment after its first checkpoint (drawn from a generator seeded by the
    command), before it finishes."""
    proc = start_recipe(script, *overrides, f"hydra.run.dir={out}", cwd=cwd)
    deadline = time.monotonic() + 300
    while not (out / "checkpoint.pt").is_file():
        assert proc.poll() is None, "the run ended before its first checkpoint"
        assert time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(random.Random(" ".join((script, *overrides))).uniform(0.0, 0.3))  # seeded: the same moment each run
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL, "the run finished before it could be killed"


FAULTS = [
    ("gridworld", ("algorithm=cbp", "iterations=600", "seeds=[1,2]", "checkpoint_every=20")),
    ("gridworld", ("algorithm=smdpo", "estimator=td", "n_samples=10", "iterations=200", "seeds=[1,2]",
                   "checkpoint_every=10")),
    ("cartpole", ("algorithm=smdpo", "algorithm.init_std=0", "trajectories=3", "iterations=4", "seeds=[1,2]",
                  "checkpoint_every=1")),
    ("cartpole", ("algorithm=gda", "trajectories=3", "iterations=4", "seeds=[1,2]", "checkpoint_every=1")),
    ("cartpole", ("algorithm=cbp", "trajectories=3", "iterations=4", "seeds=[1,2]", "checkpoint_every=1")),
]  # fmt: skip


@pytest.mark.parametrize(
    ("script", "overrides"), FAULTS, ids=["gw-exact-cbp", "gw-td-smdpo", "cp-smdpo", "cp-gda", "cp-cbp"]
)
def test_7_a_killed_run_resumes_to_the_uninterrupted_numbers(tmp_path, caplog, script, overrides):
    """Killed in a process of its own; resumed (``resume=true`` is the default) and run straight in this one."""
    overrides = (*overrides, "figure=false", "progress=false", "threads=1")
    killed = tmp_path / "killed"
    _kill_midway(script, overrides, killed, tmp_path)
    experiment = gridworld_experiment if script == "gridworld" else cartpole_experiment
    with caplog.at_level("INFO", logger="reproduction.runs"):
        experiment(compose_recipe(script, *overrides), killed)
    assert f"resuming from {killed / 'checkpoint.pt'}" in caplog.text
    experiment(compose_recipe(script, *overrides, "checkpoint_every=0"), tmp_path / "straight")
    assert (killed / "metrics.csv").read_bytes() == (tmp_path / "straight" / "metrics.csv").read_bytes()
    assert not (killed / "checkpoint.pt").exists()


# ------------------------------------------------------------------------------ 8: a seed is a run of its own
def test_8_a_cartpole_seed_gives_the_same_rows_in_any_batch_and_position():
    tables = {seeds: cartpole_table(cartpole_run("gda", list(seeds), 3), 4) for seeds in ((1,), (2,), (1, 2), (2, 1))}

    def rows(seeds, seed):
        part = tables[seeds].where(tables[seeds]["seed"] == seed)
        return np.stack([part["return"], part["cv_0"], part["lam_1"]])

    for seed in (1, 2):
        alone = rows((seed,), seed)
        np.testing.assert_array_equal(rows((1, 2), seed), alone)
        np.testing.assert_array_equal(rows((2, 1), seed), alone)
    with pytest.raises(ValueError, match=r"seeds must be distinct, got \[1, 1\]"):
        cartpole_run("gda", [1, 1], 3)


# ------------------------------------------------------------------------------ 9: every message names its parameter
@pytest.mark.parametrize(
    ("recipe", "override", "message"),
    [
        ("gridworld", "iterations=abc", "iterations must be an integer >= 1, got 'abc'"),
        ("gridworld", "seeds=[a]", "seeds must be an integer >= 0, got 'a'"),
        ("gridworld", "seeds=3", "seeds must be a list of integers, got 3"),
        ("gridworld", "seeds=[1.5]", "seeds must be an integer >= 0, got 1.5"),
        ("gridworld", "seeds=[1,1]", "seeds must be distinct"),
        ("gridworld", "grid=abc", "grid must be a mapping {hyperparameter: [values]}, got 'abc'"),
        ("gridworld", "grid={eta:1}", "grid.eta must be a non-empty list of values, got 1"),
        ("gridworld", "env.threshold=abc", "one per constraint) must be a real number, got 'abc'"),
        ("gridworld", "initial_multiplier=-1", "initial_multiplier must be a number in [0.0, inf], got -1"),
        ("gridworld", "max_multiplier=0", "max_multiplier must be a number in (0.0, inf], got 0"),
        ("gridworld", "checkpoint_every=-1", "checkpoint_every must be an integer >= 0, got -1"),
        ("cartpole", "seeds=[-1]", "seeds must be an integer >= 0, got -1"),
        ("cartpole", "trajectories=x", "trajectories must be an integer >= 1, got 'x'"),
    ],
)
def test_9_bad_overrides_name_their_parameter(tmp_path, recipe, override, message):
    experiment = gridworld_experiment if recipe == "gridworld" else cartpole_experiment
    with pytest.raises(ConfigError) as err:
        experiment(compose_recipe(recipe, *(GW if recipe == "gridworld" else CP), override), tmp_path)
    assert message in str(err.value)
    assert not (tmp_path / "metrics.csv").exists()


def test_9_threads_and_the_one_line_message_from_the_command_line(tmp_path):
    proc = run_recipe("cartpole", *CP, "threads=abc", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "cartpole: invalid configuration: threads must be an integer >= 1, got 'abc'" in proc.stderr


@pytest.mark.parametrize("override", ["env.threshold=-100", "max_multiplier=0.5"])
def test_9_a_slack_threshold_or_small_bound_clips_lambda_0_with_a_warning(tmp_path, override):
    with pytest.warns(UserWarning, match="exceeds lambda_max"):
        result = gridworld_experiment(compose_recipe("gridworld", *GW, override), tmp_path)
    assert (result.table["lam"] <= result.final_multipliers.max().item() + 1.0).all()
    lam_max = result.table["lam"][result.table["iteration"] == 0]
    assert (lam_max < 1.0).all()  # λ₀ = 1 clipped to λ_max < 1


# ------------------------------------------------------------------------------ 10: files and orphans
def test_10_result_files_get_the_ordinary_mode(tmp_path):
    old = os.umask(0o022)
    try:
        gridworld_experiment(compose_recipe("gridworld", *GW, "figure=false"), tmp_path)
    finally:
        os.umask(old)
    for name in ("metrics.csv", "complete.json", "config.json", "policy.pt"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644, name


def test_10_a_sweep_worker_exits_when_the_sweep_process_dies(tmp_path):
    child = (
        "import time; from reproduction.launchers import exit_with_sweep; exit_with_sweep(0.1); "
        "print('watching', flush=True); time.sleep(60)"
    )
    parent = (
        "import os, subprocess, sys, time; os.environ['TORCHRL_CMDP_SWEEP_PID'] = str(os.getpid()); "
        f"p = subprocess.Popen([sys.executable, '-c', {child!r}]); print(p.pid, flush=True); time.sleep(60)"
    )
    proc = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True)
    worker = int(proc.stdout.readline())
    assert proc.stdout.readline().strip() == "watching"  # the worker says so once it watches (shared stdout)
    assert _alive(worker)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 10
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(worker)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return "State:\tZ" not in f.read()
    except FileNotFoundError:
        return False
