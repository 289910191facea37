"""Checkpoints load with ``weights_only=True``: a file that is not ours is refused and nothing in it runs."""

import pathlib

import pytest
import torch

from reproduction.runs import busy_cores_warning
from tests.conftest import run_recipe
from torchrl_cmdp.io.checkpoint import Checkpoints, UntrustedCheckpointError, load_checkpoint, save_checkpoint


class _Payload:
    """Unpickling this touches ``marker``: what a malicious checkpoint would do with arbitrary code."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


def _malicious(path: pathlib.Path, marker: pathlib.Path) -> None:
    torch.save({"trainer": _Payload(marker), "rows": [], "iteration": 1}, path)


def test_our_checkpoints_round_trip_and_a_payload_is_refused(tmp_path):
    state = {"trainer": {"w": torch.arange(3.0), "gen": torch.Generator().get_state()}, "rows": [{"a": 1.5}]}
    save_checkpoint(tmp_path / "ok.pt", state)
    loaded = load_checkpoint(tmp_path / "ok.pt")
    assert torch.equal(loaded["trainer"]["w"], state["trainer"]["w"]) and loaded["rows"] == [{"a": 1.5}]
    marker = tmp_path / "pwned"
    _malicious(tmp_path / "bad.pt", marker)
    with pytest.raises(UntrustedCheckpointError, match="bad.pt is not a torchrl_cmdp checkpoint"):
        load_checkpoint(tmp_path / "bad.pt")
    assert not marker.exists()


def test_checkpoints_are_due_on_their_period_and_refuse_another_runs_file(tmp_path):
    every3 = Checkpoints(tmp_path / "checkpoint.pt", 3)
    assert [i for i in range(1, 10) if every3.due(i)] == [3, 6, 9] and every3.load("sweep a") is None
    assert not Checkpoints(tmp_path / "checkpoint.pt", 0).due(3) and not Checkpoints(None, 3).due(3)
    every3.save({"done": {0: torch.ones(2)}, "current": None}, identity="sweep a")
    assert torch.equal(every3.load("sweep a")["done"][0], torch.ones(2))
    with pytest.raises(ValueError, match="checkpoint.pt belongs to another run"):
        every3.load("sweep b")
    with pytest.raises(ValueError, match="belongs to another run"):  # an on-policy run has no identity
        every3.load()


@pytest.mark.slow
def test_resume_refuses_a_malicious_checkpoint_without_running_it(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    marker = tmp_path / "pwned"
    _malicious(run / "checkpoint.pt", marker)
    proc = run_recipe(
        "safe_control", "resume=true", "iterations=2", "seeds=[1]", "figure=false", f"hydra.run.dir={run}", cwd=tmp_path
    )
    assert proc.returncode != 0
    assert "checkpoint.pt is not a torchrl_cmdp checkpoint" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not marker.exists()


def test_threads_above_one_on_a_busy_machine_warn():
    assert busy_cores_warning(2, load_average=1.5, cores=2) is not None  # one core left, more than one busy
    assert "threads=1" in busy_cores_warning(2, load_average=1.5, cores=2)
    assert busy_cores_warning(2, load_average=0.2, cores=2) is None
    assert busy_cores_warning(1, load_average=8.0, cores=2) is None  # one thread never waits on another


def test_rows_with_a_new_column_after_a_resume_rewrite_the_file_with_it(tmp_path):
    """A checkpoint written before a column existed (e.g. ``cpu_seconds``) resumes: the file gains the column, the
    older rows' cells empty, every row kept."""
    from tensordict import TensorDict

    from torchrl_cmdp.io.checkpoint import MetricsCSV

    metrics = MetricsCSV(tmp_path / "metrics.csv", {}, [{"seed": 1}])
    metrics.restore([{"seed": 1, "iteration": 0, "a": 1.0}])
    metrics.append(1, TensorDict(a=torch.tensor([2.0]), b=torch.tensor([3.0]), batch_size=[1]))
    assert (tmp_path / "metrics.csv").read_text().splitlines() == ["seed,iteration,a,b", "1,0,1.0,", "1,1,2.0,3.0"]


def test_restored_rows_whose_columns_grow_are_written_under_every_column(tmp_path):
    """A checkpoint's rows need not share their columns (an off-policy run's warm-up rows have no losses, the rows
    after it have): the restored file has every column, in first-seen order, the missing cells empty."""
    from torchrl_cmdp.io.checkpoint import MetricsCSV

    metrics = MetricsCSV(tmp_path / "metrics.csv", {}, [{"seed": 1}])
    metrics.restore([{"seed": 1, "iteration": 0, "a": 1.0}, {"seed": 1, "iteration": 1, "a": 2.0, "loss": 0.5}])
    assert (tmp_path / "metrics.csv").read_text().splitlines() == ["seed,iteration,a,loss", "1,0,1.0,", "1,1,2.0,0.5"]
