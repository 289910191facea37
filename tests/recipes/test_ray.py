"""Scale-out on a local Ray cluster (127.0.0.1, 2 CPUs): Hydra's Ray launcher and TorchRL's Ray collector.

Skipped only when the ``ray`` extra (``pip install -e ".[ray]"``) is not installed; ``.ci/run`` installs it.
"""

import csv
import os

import pytest

from tests.conftest import compose_recipe, run_python, run_recipe

pytest.importorskip("ray")
pytest.importorskip("hydra_plugins.hydra_ray_launcher")

from reproduction.launchers import LOCAL_ONLY, local_ray_cluster  # noqa: E402

# end-to-end recipe runs (CI runs them: pytest -m 'not slow' skips them), on one worker: they share the Ray head
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]

SWEEP = ("-m", "algorithm=smdpo,gda", "iterations=30", "seeds=[1,2]", "figure=false", "progress=false")


@pytest.fixture(scope="module")
def ray_head():
    assert os.environ.get(LOCAL_ONLY) == "0"  # set in conftest, before Ray is imported: Ray stays on 127.0.0.1
    with local_ray_cluster(num_cpus=2) as address:
        yield address


def _tables(sweep_dir):
    return {p.parent.name: p.read_text() for p in sorted(sweep_dir.glob("*/metrics.csv"))}


def test_gridworld_sweep_on_ray_equals_the_runs_in_process(tmp_path, ray_head):
    """The jobs of a Ray sweep give the numbers of the same runs without a launcher (model-based: deterministic);
    the run store's skip-and-redo does not depend on the launcher (tests/trainers/test_sweep.py checks it with
    joblib)."""
    from gridworld import experiment

    on_ray = ("hydra/launcher=ray_cluster", f"hydra.launcher.ray.init.address={ray_head}")
    ray_dir = tmp_path / "ray"
    proc = run_recipe("gridworld", *SWEEP, *on_ray, f"hydra.sweep.dir={ray_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    ray_tables = _tables(ray_dir)
    assert len(ray_tables) == 2 and len(list(ray_dir.glob("*/complete.json"))) == 2
    for algorithm in ("smdpo", "gda"):
        run = tmp_path / "local" / algorithm
        experiment(compose_recipe("gridworld", f"algorithm={algorithm}", *SWEEP[2:]), run)
        (job,) = (name for name in ray_tables if name.startswith(f"algorithm={algorithm},"))
        assert ray_tables[job] == (run / "metrics.csv").read_text()


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_neural_run_with_the_ray_collector_matches_the_single_collector_in_distribution(tmp_path, ray_head):
    """Worker processes sample actions with their own generators (not bit-reproducible): compare statistics."""
    from safe_control import experiment

    common = ("seeds=[1,2]", "iterations=1", "figure=false", "progress=false")
    experiment(compose_recipe("safe_control", *common), tmp_path / "single")  # the single collector, in process
    remote = run_recipe(
        "safe_control",
        *common,
        "collector.kind=ray",
        "collector.workers=2",
        f"collector.ray_address={ray_head}",
        f"hydra.run.dir={tmp_path}/ray",
        cwd=tmp_path,
    )
    assert remote.returncode == 0, remote.stderr
    a, b = _rows(tmp_path / "single" / "metrics.csv"), _rows(tmp_path / "ray" / "metrics.csv")
    assert [r["frames"] for r in a] == [r["frames"] for r in b] == ["3200", "3200"]
    # the same initial policy (seeded networks) on a random-ish CartPole: ≈ 22-step episodes, ≈ 145 per seed
    for key, tolerance in (("episode_length", 0.2), ("episode_cost_1", 0.25)):
        mean_a = sum(float(r[key]) for r in a) / 2
        mean_b = sum(float(r[key]) for r in b) / 2
        assert abs(mean_a - mean_b) <= tolerance * mean_a, (key, mean_a, mean_b)


def test_ray_collector_workers_act_with_the_trainers_current_weights(tmp_path, ray_head):
    """In a process of its own, as a user's script would be: a driver inside pytest's process once waited forever
    in Ray's GCS connect (seen here beside a benchmark job); a subprocess with a timeout fails instead of hanging."""
    check = (
        "from tests.recipes.test_safe_control import collected_log_probs_match_the_local_actor as check; "
        f"check('ray', ray_address={ray_head!r}); print('weights checked')"
    )
    proc = run_python(check, cwd=tmp_path)
    assert proc.returncode == 0 and "weights checked" in proc.stdout, proc.stderr
