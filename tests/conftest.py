import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from reproduction.runs import gridworld_dual_settings
from tests import forked
from torchrl_cmdp.estimators import EstimatorConfig

ROOT = Path(__file__).resolve().parents[1]
# the recipes' experiment functions are imported by the tests (and pickled by reference into report workers)
if str(ROOT / "recipes") not in sys.path:
    sys.path.append(str(ROOT / "recipes"))

# Ray, if a test uses it, stays on the loopback interface (read by Ray when it is first imported): without this
# it replaces 127.0.0.1 by the machine's network address (reproduction.launchers.LOCAL_ONLY).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

#: the longest tests (by --durations), handed out first so that pytest-xdist's workers finish together
LONGEST_FIRST = (
    "tests/recipes/test_ray.py",
    "test_shortened_defaults_reach_the_level",
    "test_a_search_killed_during_a_trial_resumes",
    "test_a_committed_cells_first_iterations_reproduce",
    "test_the_wheel_runs_the_main_job",
    "test_report_at_small_scale",
    "test_joblib_multirun_resumes",
    "test_shortened_table_3_runs_reach_the_level",
    "test_a_seeds_rows_are_the_same_alone_and_in_any_batch",
    "test_a_killed_run_resumes_with_its_replay_buffer",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        return next((i for i, part in enumerate(LONGEST_FIRST) if part in item.nodeid), len(LONGEST_FIRST))

    items.sort(key=rank)  # stable: the rest keep their order


def run_recipe(
    script: str, *overrides: str, cwd, timeout: int = 600, importable: bool = False, env: dict | None = None
) -> subprocess.CompletedProcess:
    """Run ``recipes/<script>.py`` with Hydra overrides in a process of its own, forked from a warm server
    (``tests/forked.py``: set up as a fresh one, one torch thread); ``importable``: the repository's root and its
    recipes on its ``PYTHONPATH`` (for ``tests.<module>`` targets); ``env``: variables set beside this process's."""
    return forked.run(_recipe(script, overrides), cwd, _environment(importable, env), timeout)


def start_recipe(script: str, *overrides: str, cwd, stderr=os.devnull, new_session: bool = False):
    """:func:`run_recipe` started, not waited for (``forked.start``: ``pid``, ``poll``, ``wait``, ``send_signal``,
    ``kill``), its stdout discarded and its stderr written to the file ``stderr``; ``new_session``: its own process
    group (for ``os.killpg``)."""
    return forked.start(_recipe(script, overrides), cwd, _environment(), stderr=stderr, new_session=new_session)


def run_python(code: str, *, cwd, timeout: int = 600, fresh: bool = False) -> subprocess.CompletedProcess:
    """Run ``python -c code`` in a process of its own, as :func:`run_recipe` does (one torch thread, the
    repository's root and its recipes importable, as in this one); ``fresh``: a new interpreter, nothing imported
    before the code runs."""
    return forked.run(["-c", code], cwd, _environment(importable=True), timeout, fresh)


def _recipe(script: str, overrides: tuple[str, ...]) -> list[str]:
    return [str(ROOT / "recipes" / f"{script}.py"), *overrides]


def _environment(importable: bool = False, extra: dict | None = None) -> dict[str, str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", **(extra or {})}
    if importable:
        paths = (str(ROOT), str(ROOT / "recipes"), os.environ.get("PYTHONPATH"))
        env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
    return env


def _cartpole_env_settings() -> dict:
    """The safe-control recipe's CartPole settings (``recipes/config/safe_control/env/cartpole.yaml``, the one
    source): budgets, horizon and observation normalisation, for ``make_cartpole(**CARTPOLE)``."""
    import yaml

    values = yaml.safe_load((ROOT / "recipes" / "config" / "safe_control" / "env" / "cartpole.yaml").read_text())
    return {k: values[k] for k in ("budgets", "max_episode_steps", "normalize_observations")}


CARTPOLE = _cartpole_env_settings()


def _network_settings() -> dict:
    import yaml

    values = yaml.safe_load((ROOT / "recipes" / "config" / "safe_control" / "safe_control.yaml").read_text())
    return dict(values["network"])


#: the safe-control recipe's networks (its YAML, the one source): ``make_actor(..., **NET)``, ``make_critic(...,
#: **CRITIC)`` (without the actor's own settings)
NET = _network_settings()
CRITIC = {k: v for k, v in NET.items() if k not in ("distribution", "init_std")}


#: the gridworld recipe's dual settings (its YAML): ``run_tabular_sweep(..., **DUAL)``; with the exact estimator
#: (model-based): ``**EXACT``
DUAL = gridworld_dual_settings()
EXACT = {"estimator": EstimatorConfig("exact"), **DUAL}


def compose_recipe(recipe: str, *overrides: str) -> dict:
    """``recipes/config/<dir>/<recipe>.yaml`` composed with Hydra ``overrides``, as a resolved plain dict (``<dir>``:
    the recipe's, or the one it shares, ``reproduction.runs.CONFIG_DIRS``)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from reproduction.runs import CONFIG_DIRS

    config_dir = ROOT / "recipes" / "config" / CONFIG_DIRS.get(recipe, recipe)
    with initialize_config_dir(config_dir=str(config_dir), version_base=None):
        return OmegaConf.to_container(compose(config_name=recipe, overrides=list(overrides)), resolve=True)


@pytest.fixture(autouse=True)
def _one_thread():
    """Deterministic, non-oversubscribed torch on the 2-core CI machines (docs/conventions.md §threads)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def random_cmdp(seed: int, n_states: int = 4, n_actions: int = 3, gamma: float = 0.8, quantile: float = 0.5):
    """A small random CMDP with a utility constraint whose threshold is strictly feasible."""
    from torchrl_cmdp.constraints import Constraint, ConstraintSet
    from torchrl_cmdp.envs import TabularCMDP
    from torchrl_cmdp.exact import best_constraint_values

    g = torch.Generator().manual_seed(seed)
    P = torch.rand(n_states, n_actions, n_states, generator=g, dtype=torch.float64) ** 3
    P = P / P.sum(-1, keepdim=True)
    reward = torch.rand(n_states, n_actions, generator=g, dtype=torch.float64)
    cost = torch.rand(n_states, n_actions, 1, generator=g, dtype=torch.float64)
    rho = torch.rand(n_states, generator=g, dtype=torch.float64)
    rho = rho / rho.sum()
    loose = TabularCMDP(P, reward, cost, rho, gamma, ConstraintSet([Constraint(0.0)]))
    best = best_constraint_values(loose)[0].item()
    worst = -best_constraint_values(loose.replace(cost=-cost))[0].item()
    threshold = worst + quantile * (best - worst)
    return loose.replace(constraints=ConstraintSet([Constraint(threshold, "utility", "c")]))


def cartpole_run(algorithm: str, seeds: list[int], trajectories: int = 50, hyperparameters: dict | None = None):
    """The CartPole recipe's parts (``recipes/cartpole.py`` ``build``) for ``algorithm`` with Table 3's
    hyperparameters (``hyperparameters`` overriding), ``seeds`` and ``trajectories``; the rest the recipe's YAML."""
    from cartpole import build

    cfg = compose_recipe("cartpole")
    cfg.update(algorithm={"name": algorithm, **(hyperparameters or {})}, seeds=list(seeds), trajectories=trajectories)
    return build(cfg)[0]


def cartpole_table(run, iterations: int):
    """The rows of ``iterations`` iterations of the CartPole recipe's loop (``recipes/cartpole.py`` ``train``) on
    ``run``, without its files."""
    from cartpole import train

    from torchrl_cmdp.io.checkpoint import Checkpoints, MetricsCSV

    rows = MetricsCSV(None, {}, [{"seed": s} for s in run.seeds])
    train(run, iterations, rows, Checkpoints(None, 0))
    run.shutdown()
    return rows.table()


def linear_policy(trainer):
    """The linear policy inside a CartPole trainer's actor (``make_linear_actor``: features → logits → action)."""
    return trainer.actor[0][1].module


def kill_after_rows(recipe: str, args: tuple[str, ...], run_dir: Path, rows: int, cwd: Path) -> None:
    """Run ``recipes/<recipe>.py`` with ``args`` into ``run_dir`` in a process of its own (as :func:`run_recipe`)
    and SIGKILL it once its ``metrics.csv`` holds ``rows`` rows; fails if it ended first."""
    import csv
    import signal
    import time

    proc = start_recipe(recipe, *args, f"hydra.run.dir={run_dir}", cwd=cwd)
    deadline, metrics = time.time() + 300, run_dir / "metrics.csv"
    while time.time() < deadline and proc.poll() is None:
        if metrics.is_file():
            with open(metrics) as f:
                if len(list(csv.DictReader(f))) >= rows:
                    break
        time.sleep(0.005)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
