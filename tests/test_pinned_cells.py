"""Same seed, same numbers: the first iterations of committed benchmark cells, re-run by today's code, equal their
committed ``metrics.csv`` rows in every column but time (the refactors of the update loop move no number)."""

import csv
import sys
from pathlib import Path

import pytest

from tests.conftest import compose_recipe
from torchrl_cmdp.io.checkpoint import TIMING_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_safe_velocity import RUNS, settings  # noqa: E402


def _rows(path: Path, iterations: int) -> list[dict[str, str]]:
    with open(path) as f:
        return [
            {k: v for k, v in row.items() if k not in TIMING_COLUMNS}
            for row in csv.DictReader(f)
            if int(row["iteration"]) < iterations
        ]


@pytest.mark.parametrize(
    ("task", "cell", "iterations"),
    [
        ("halfcheetah_velocity", "smdpo", 2),  # epochs of minibatches, Adam per seed, the sMDPO loss
        ("hopper_velocity", "gda", 1),  # the trust-region step (natural gradient), the critics' epochs
        ("halfcheetah_velocity", "cpo", 1),  # CPO's step: the linearised episode costs and the violations
    ],
)
def test_a_committed_cells_first_iterations_reproduce_bit_for_bit(tmp_path, task, cell, iterations):
    from omegaconf import OmegaConf
    from safe_control import main

    preset, overrides = settings(task, cell)
    cfg = compose_recipe(
        "safe_control", f"env={task}", f"algorithm={preset}", "seeds=[1,2,3]", *overrides,
        f"iterations={iterations}", "checkpoint_every=0", "figure=false", "progress=false",
    )  # fmt: skip
    main(OmegaConf.create(cfg), tmp_path)
    committed = _rows(RUNS / task / cell / "seeds" / "metrics.csv", iterations)
    assert len(committed) == 3 * iterations
    assert _rows(tmp_path / "metrics.csv", iterations) == committed
