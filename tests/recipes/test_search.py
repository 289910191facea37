"""sMDPO's Optuna search through Hydra's sweeper: the best value is the best trial's recorded score, and a search
run again in the same directory skips its finished trials and ends with the same result."""

import json

import pytest
import yaml

from tests.conftest import run_recipe

pytestmark = pytest.mark.slow  # end-to-end recipe runs (CI runs them: pytest -m 'not slow' skips them)

#: two trials of one CartPole iteration each (small envs)
SEARCH = (
    "-m",
    "+search=smdpo",
    "env=cartpole",
    "env.envs_per_seed=4",
    "env.steps_per_env=50",
    "iterations=2",
    "checkpoint_every=0",
    "hydra.sweeper.n_trials=2",
    "hydra.sweeper.sampler.n_startup_trials=1",
)


def test_search_records_the_best_trial_and_resumes_without_retraining(tmp_path):
    sweep = tmp_path / "search"
    first = run_recipe("safe_control", *SEARCH, f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    trials = sorted(sweep.glob("trial_*"))
    assert len(trials) == 2
    scores = [json.loads((t / "complete.json").read_text())["score"] for t in trials]
    result = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert result["best_value"] == max(scores)
    overrides = [yaml.safe_load((t / ".hydra" / "overrides.yaml").read_text()) for t in trials]
    assert all(any(o.startswith("algorithm.primal.eta=") for o in trial) for trial in overrides)
    metrics = {t.name: (t / "metrics.csv").read_bytes() for t in trials}

    again = run_recipe("safe_control", *SEARCH, f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.count("skipped (resume=false reruns it)") == 2  # the same proposals, nothing retrained
    assert yaml.safe_load((sweep / "optimization_results.yaml").read_text()) == result
    assert {t.name: (t / "metrics.csv").read_bytes() for t in sorted(sweep.glob("trial_*"))} == metrics
