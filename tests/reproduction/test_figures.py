"""The learning-curve figure's grouping: one curve per configuration, whatever metric columns a run writes."""

from pathlib import Path

from reproduction.figures import curves
from torchrl_cmdp.io.tables import Table

CELL = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "off_policy" / "runs"


def test_timing_and_off_policy_metric_columns_are_not_configurations():
    """The committed SAC-Lagrangian cell (``cpu_seconds``, ``raw_seconds_per_1e6``, ``alpha``, ``actor_entropy``,
    ``cost_action_value_0`` beside the on-policy columns): one curve of 300 iterations, its mean the seeds' mean."""
    table = Table.read_csv(CELL / "halfcheetah_velocity" / "sac_lag" / "300000_steps" / "metrics.csv")
    found = curves(table, "episode_return", facet="")
    assert [label for _, label in found] == ["sac_lag"]
    iterations, mean, _ = next(iter(found.values()))
    assert len(iterations) == 300
    last = table.where(table["iteration"] == 299)["episode_return"].astype(float)
    assert abs(mean[-1] - last.mean()) < 1e-9
