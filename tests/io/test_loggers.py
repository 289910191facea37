"""logger=tensorboard writes TorchRL TensorBoard event files beside metrics.csv (read back with tensorboard's own
event reader); the default writes metrics.csv only."""

import csv

import pytest
from safe_control import experiment
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from tests.conftest import compose_recipe
from torchrl_cmdp.io.loggers import MetricsLogger

SHORT = ("iterations=2", "seeds=[1,2]", "env.envs_per_seed=4", "env.steps_per_env=50", "algorithm.minibatch_size=50",
         "algorithm.epochs=2", "figure=false", "progress=false")  # fmt: skip


def test_the_default_logger_writes_metrics_csv_only(tmp_path):
    experiment(compose_recipe("safe_control", *SHORT), tmp_path)
    assert (tmp_path / "metrics.csv").is_file() and not list(tmp_path.rglob("events.out.tfevents.*"))
    with pytest.raises(ValueError, match="logger must be one of"):
        MetricsLogger("neptune", tmp_path, "x", id_columns=("seed",))


@pytest.mark.parametrize(
    ("recipe", "overrides", "column"),
    [
        ("safe_control", SHORT, "episode_cost_1"),
        ("cartpole", ("iterations=2", "seeds=[1,2]", "trajectories=5"), "cv_1"),
        ("gridworld", ("iterations=3", "seeds=[1,2]"), "og"),
    ],
)
def test_tensorboard_event_files_hold_the_metrics_rows(tmp_path, recipe, overrides, column):
    module = __import__(recipe)
    module.experiment(
        compose_recipe(recipe, *overrides, "logger=tensorboard", "figure=false", "progress=false"), tmp_path
    )
    with open(tmp_path / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    (events,) = [p.parent for p in tmp_path.rglob("events.out.tfevents.*")]
    reader = EventAccumulator(str(events))
    reader.Reload()
    for seed in ("1", "2"):
        logged = [(e.step, e.value) for e in reader.Scalars(f"seed{seed}/{column}")]
        expected = [(int(r["iteration"]), float(r[column])) for r in rows if r["seed"] == seed]
        assert [s for s, _ in logged] == [s for s, _ in expected] and len(logged) >= 2
        assert [v for _, v in logged] == pytest.approx([v for _, v in expected], rel=1e-6, abs=1e-7)
