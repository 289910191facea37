"""sMDPO's Optuna search through Hydra's sweeper: the best value is the best trial's recorded score, and a search
run again in the same directory skips its finished trials and ends with the same result."""

import json
import os
import signal
import time

import pytest
import yaml

from tests.conftest import run_recipe, start_recipe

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


def test_a_search_killed_during_a_trial_resumes_to_the_uninterrupted_best(tmp_path):
    """8 trials of 2 CartPole iterations, the first 3 random and the rest TPE's: straight, and SIGKILLed during its
    fifth trial or later (a TPE proposal, drawn from the trials before it) and run again in the same directory. The
    finished trials are kept byte for byte, the killed one is redone and both searches end with the same best trial
    (the same sampler seed, the same scores)."""
    many = (
        *SEARCH[:-2], "hydra.sweeper.n_trials=8", "hydra.sweeper.sampler.n_startup_trials=3",
        "env.steps_per_env=250",  # 4 × 250 samples per trial: every minibatch size of the search divides them
    )  # fmt: skip
    straight = run_recipe("safe_control", *many, f"hydra.sweep.dir={tmp_path / 'straight'}", cwd=tmp_path)
    assert straight.returncode == 0, straight.stderr[-2000:]
    sweep = tmp_path / "killed"
    proc = start_recipe("safe_control", *many, f"hydra.sweep.dir={sweep}", cwd=tmp_path, new_session=True)
    deadline, unfinished = time.time() + 600, []
    while time.time() < deadline and proc.poll() is None:
        trials = list(sweep.glob("trial_*"))
        done = [t for t in trials if (t / "complete.json").is_file()]
        unfinished = [t for t in trials if (t / "metrics.csv").is_file() and t not in done]
        if len(done) >= 4 and unfinished:
            break
        time.sleep(0.005)
    assert proc.poll() is None and unfinished, "the search ended before it could be killed during a trial"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = {
        t.name: (t / "metrics.csv").read_bytes() for t in sweep.glob("trial_*") if (t / "complete.json").is_file()
    }
    again = run_recipe("safe_control", *many, f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.count("skipped (resume=false reruns it)") == len(finished)
    assert {name: (sweep / name / "metrics.csv").read_bytes() for name in finished} == finished
    assert all((t / "complete.json").is_file() for t in unfinished)  # the killed trial, redone
    assert len(list(sweep.glob("trial_*"))) == 8
    best = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert best == yaml.safe_load((tmp_path / "straight" / "optimization_results.yaml").read_text())
