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


def test_large_tensors_are_blocks_and_a_grown_tensor_rewrites_only_its_new_blocks(tmp_path, monkeypatch):
    """Blocks of 64 bytes, from 64 bytes on: a float32 [n, 4] tensor (16 bytes a row) is cut every 4 rows; a 10-row
    tensor is blocks of 4, 4 and 2 rows, and after 5 more rows only the blocks from row 8 on are new files."""
    from torchrl_cmdp.io import checkpoint as module

    monkeypatch.setattr(module, "BLOCK_BYTES", 64)
    monkeypatch.setattr(module, "LARGE_BYTES", 64)
    checkpoints = Checkpoints(tmp_path / "checkpoint.pt", 1)
    buffer, small = torch.arange(60.0).reshape(15, 4), torch.ones(3)  # 48 bytes: stays in checkpoint.pt
    checkpoints.save({"buffer": buffer[:10], "small": small})
    blocks = tmp_path / "checkpoint.blocks"
    first = {f.name: f.stat().st_mtime_ns for f in blocks.iterdir()}
    assert len(first) == 3
    state = checkpoints.load()
    assert torch.equal(state["buffer"], buffer[:10]) and torch.equal(state["small"], small)
    checkpoints.save({"buffer": buffer, "small": small})
    second = {f.name: f.stat().st_mtime_ns for f in blocks.iterdir()}
    assert len(second) == 4  # rows 0-3, 4-7, 8-11, 12-14
    assert len(set(first) & set(second)) == 2 and all(second[n] == first[n] for n in set(first) & set(second))
    assert torch.equal(checkpoints.load()["buffer"], buffer)
    checkpoints.delete()
    assert not blocks.exists() and not checkpoints.path.exists()


def test_a_kill_while_blocks_are_written_leaves_the_previous_checkpoint_whole(tmp_path, monkeypatch):
    from torchrl_cmdp.io import checkpoint as module

    monkeypatch.setattr(module, "BLOCK_BYTES", 64)
    monkeypatch.setattr(module, "LARGE_BYTES", 64)
    checkpoints = Checkpoints(tmp_path / "checkpoint.pt", 1)
    old, new = torch.zeros(8, 4), torch.ones(8, 4)
    checkpoints.save({"buffer": old})
    checkpoints.blocks.put_all({"buffer": new})  # the new blocks written, then killed before checkpoint.pt
    assert len(list(checkpoints.blocks.directory.iterdir())) == 2  # each tensor's two 4-row blocks are alike: one file
    assert torch.equal(checkpoints.load()["buffer"], old)
    checkpoints.save({"buffer": new})  # the next checkpoint drops what the last does not name
    assert len(list(checkpoints.blocks.directory.iterdir())) == 1 and torch.equal(checkpoints.load()["buffer"], new)


def test_a_missing_or_foreign_block_is_one_line_naming_it(tmp_path, monkeypatch):
    from torchrl_cmdp.io import checkpoint as module

    monkeypatch.setattr(module, "BLOCK_BYTES", 64)
    monkeypatch.setattr(module, "LARGE_BYTES", 64)
    checkpoints = Checkpoints(tmp_path / "checkpoint.pt", 1)
    checkpoints.save({"buffer": torch.arange(32.0).reshape(8, 4)})
    first, second = sorted(checkpoints.blocks.directory.iterdir())
    first.unlink()
    with pytest.raises(module.CorruptCheckpointError, match=f"names the block {first}, which is missing"):
        checkpoints.load()
    first.write_bytes(b"junk")  # bytes that are no torch file at all
    with pytest.raises(module.CorruptCheckpointError, match=f"names the block {first}, which is missing or damaged"):
        checkpoints.load()
    marker = tmp_path / "pwned"
    _malicious(first, marker)
    with pytest.raises(module.CorruptCheckpointError, match="which is missing or damaged"):
        checkpoints.load()
    assert not marker.exists()


@pytest.mark.parametrize("junk", [b"junk", b"\x80\x02junkjunkjunk", b"hello world"])
def test_a_checkpoint_of_bytes_that_are_no_torch_file_is_one_line_naming_it(tmp_path, junk):
    from torchrl_cmdp.io.checkpoint import CorruptCheckpointError

    (tmp_path / "checkpoint.pt").write_bytes(junk)
    with pytest.raises(CorruptCheckpointError, match="checkpoint.pt is damaged"):
        load_checkpoint(tmp_path / "checkpoint.pt")
