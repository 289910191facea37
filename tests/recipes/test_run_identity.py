"""Runs one can trust (docs/conventions.md §run directories, §fingerprint, §faults): a run's fingerprint, resume
that refuses a changed configuration, one process per run directory, damaged checkpoints, a kill while one is
written, a full disk, and a cost key the env never reports."""

import csv
import errno
import fcntl
import json
import os
import signal
import subprocess
import time

import pytest
from safe_control import experiment as safe_control_experiment

import torchrl_cmdp.io.checkpoint as checkpoint_module
from tests import forked
from tests.conftest import compose_recipe, run_python, run_recipe, start_recipe
from torchrl_cmdp.io.checkpoint import TIMING_COLUMNS, load_checkpoint, save_checkpoint
from torchrl_cmdp.io.store import VOLATILE_KEYS, RunStore, fingerprint

CARTPOLE = (
    *("env=cartpole", "algorithm=ppo_lag", "seeds=[1]", "env.envs_per_seed=4", "env.steps_per_env=50"),
    *("algorithm.minibatch_size=50", "algorithm.epochs=2", "progress=false", "figure=false", "eval_every=0"),
)
#: a short run of each recipe
RECIPES = {
    "safe_control": (*CARTPOLE, "iterations=2"),
    "cartpole": ("iterations=2", "trajectories=2", "seeds=[1]", "progress=false", "figure=false"),
    "gridworld": ("iterations=5", "seeds=[1]", "progress=false", "figure=false"),
}


def started_until(code: str, line: str, cwd) -> "forked.Child | subprocess.Popen":
    """``python -c code`` started in a process of its own, once it has printed ``line``."""
    stdout = cwd / f"stdout_{time.monotonic_ns()}"
    proc, deadline = forked.start(["-c", code], cwd, dict(os.environ), stdout=stdout), time.monotonic() + 300
    while line not in (stdout.read_text() if stdout.is_file() else ""):
        assert proc.poll() is None and time.monotonic() < deadline, f"the process ended or hung before {line!r}"
        time.sleep(0.005)
    return proc


def snapshot(directory):
    return {p.relative_to(directory): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def test_the_fingerprint_ignores_only_the_volatile_keys():
    cfg = compose_recipe("safe_control", *CARTPOLE)
    base = fingerprint(cfg)
    assert len(base) == 16 and fingerprint(dict(cfg)) == base
    for key in VOLATILE_KEYS:
        assert fingerprint({**cfg, key: "something else"}) == base
    assert fingerprint({**cfg, "iterations": 7}) != base
    changed = compose_recipe("safe_control", *CARTPOLE, "algorithm.actor_optimizer.lr=0.5")
    assert fingerprint(changed) != base


def test_resume_with_a_changed_configuration_is_refused_in_one_line_touching_nothing(tmp_path):
    out = tmp_path / "D"
    proc = run_recipe("safe_control", *RECIPES["safe_control"], f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((out / "complete.json").read_text())
    assert record["fingerprint"] == json.loads((out / "config.json").read_text())["fingerprint"]
    before = snapshot(out)
    lr = compose_recipe("safe_control", *CARTPOLE)["algorithm"]["actor_optimizer"]["lr"]
    again = run_recipe(
        "safe_control", *RECIPES["safe_control"], "algorithm.actor_optimizer.lr=0.5", "resume=true",
        f"hydra.run.dir={out}", cwd=tmp_path,
    )  # fmt: skip
    assert again.returncode != 0
    message = again.stderr.strip().splitlines()
    assert len(message) == 1 and "Traceback" not in again.stderr
    assert f"algorithm.actor_optimizer.lr: {json.dumps(lr)} → 0.5" in message[0]
    assert snapshot(out) == before  # .hydra/ and the log included: refused before Hydra started


@pytest.mark.parametrize("recipe", list(RECIPES))
def test_a_second_process_on_a_run_directory_is_refused_and_a_killed_one_leaves_nothing_stuck(tmp_path, recipe):
    out = tmp_path / "D"
    out.mkdir()
    holder = started_until(  # another process holds the directory (as a running recipe does)
        f"from torchrl_cmdp.io.store import RunStore; store = RunStore({str(out)!r}); store.lock(); "
        "print('held', flush=True); import time; time.sleep(600)", "held", tmp_path,
    )  # fmt: skip
    before = snapshot(out)
    proc = run_recipe(recipe, *RECIPES[recipe], f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert f"is in use by another process (pid {holder.pid})" in proc.stderr.strip().splitlines()[-1]
    assert snapshot(out) == before
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    proc = run_recipe(recipe, *RECIPES[recipe], f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (out / "complete.json").is_file()


def test_two_runs_started_together_on_one_directory_leave_one_whole_run(tmp_path):
    out = tmp_path / "D"
    args = (*CARTPOLE, "iterations=4", f"hydra.run.dir={out}")
    stderr = {a: tmp_path / f"stderr_{a}" for a in ("ppo_lag", "smdpo")}
    procs = [start_recipe("safe_control", *args, f"algorithm={a}", cwd=tmp_path, stderr=stderr[a]) for a in stderr]
    results = [(p.wait(timeout=600), path.read_text()) for p, path in zip(procs, stderr.values(), strict=True)]
    assert sorted(code != 0 for code, _ in results) == [False, True]
    loser = next(err for code, err in results if code)
    assert "in use by another process" in loser or "holds a run of another configuration" in loser
    winner = json.loads((out / "complete.json").read_text())["config"]["algorithm"]["name"]
    rows = (out / "metrics.csv").read_text().splitlines()[1:]
    assert len(rows) == 4 and all(r.startswith(f"{winner},") for r in rows)


def test_a_damaged_checkpoint_is_one_line_naming_the_file(tmp_path):
    out = tmp_path / "D"
    args = (*CARTPOLE, "iterations=2", "checkpoint_every=1")
    assert safe_control_experiment(compose_recipe("safe_control", *args), out) is not None
    (out / "complete.json").unlink()
    (out / "checkpoint.pt").write_bytes(b"PK\x03\x04 not a whole zip")  # as a kill mid-copy leaves it
    proc = run_recipe("safe_control", *args, "resume=true", f"hydra.run.dir={out}", cwd=tmp_path)
    last = proc.stderr.strip().splitlines()
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert f"{out / 'checkpoint.pt'} is damaged" in last[-1] and "delete it to start the run afresh" in last[-1]


def test_a_kill_while_a_checkpoint_is_written_keeps_the_old_one(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"iteration": 1, "rows": [{"a": 1}]})
    code = f"""
import time, torch
from torchrl_cmdp.io.checkpoint import save_checkpoint
real = torch.save
def slow(obj, f):
    f.write(b"PK half of it")
    f.flush()
    print("writing", flush=True)
    time.sleep(600)
torch.save = slow
save_checkpoint(r"{path}", {{"iteration": 2, "rows": []}})
"""
    proc = started_until(code, "writing", tmp_path)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert load_checkpoint(path)["iteration"] == 1  # the rename never happened


def test_a_full_disk_while_rows_are_written_keeps_the_rows_and_the_run_resumes(tmp_path, monkeypatch):
    args = (*CARTPOLE, "iterations=4", "checkpoint_every=1")
    straight = tmp_path / "straight"
    safe_control_experiment(compose_recipe("safe_control", *args), straight)
    out = tmp_path / "full"
    real, calls = checkpoint_module.os.write, []

    def full(fd, data):
        if (out / "metrics.csv").is_file() and os.fstat(fd).st_ino == os.stat(out / "metrics.csv").st_ino:
            calls.append(1)
            if len(calls) == 3:  # the third iteration's row: half of it, then the disk is full
                real(fd, bytes(data)[: len(data) // 2])
                raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data)

    monkeypatch.setattr(checkpoint_module.os, "write", full)
    with pytest.raises(checkpoint_module.DiskFullError, match=r"metrics.csv failed \(No space left on device\); the"):
        safe_control_experiment(compose_recipe("safe_control", *args), out)
    monkeypatch.undo()

    def rows(path):
        with open(path) as f:
            return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)]

    lines = (out / "metrics.csv").read_text().splitlines()
    assert len(lines) == 3 and {len(line.split(",")) for line in lines} == {len(lines[0].split(","))}  # no half row
    assert rows(out / "metrics.csv") == rows(straight / "metrics.csv")[:2]
    safe_control_experiment(compose_recipe("safe_control", *args), out)  # resume=true is the default
    assert rows(out / "metrics.csv") == rows(straight / "metrics.csv")


def test_a_cost_the_env_never_reports_is_an_error_and_one_reported_sometimes_is_not(tmp_path):
    proc = run_recipe(
        "safe_control", "env=gym", "env.id=Pendulum-v1", "env.cost=info:nokey", "env.envs_per_seed=2",
        "env.steps_per_env=1200", "seeds=[1]", "iterations=1", "eval_every=0", "algorithm.minibatch_size=1200",
        f"hydra.run.dir={tmp_path / 'D'}", cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "the cost reads info['nokey'], which the env did not report on any of its first 1000 steps" in proc.stderr
    code = """
import numpy as np, torch
from torchrl_cmdp.envs.gym import InfoReader
from tensordict import TensorDict
reader = InfoReader(["cost"], torch.Size([2]), window=3)
for step in range(5):  # reported by env 1 at step 2 only: legal, 0 elsewhere
    info = {"cost": np.array([0.0, 1.0]), "_cost": np.array([False, True])} if step == 2 else {"x": np.zeros(2)}
    td = reader(info, TensorDict(batch_size=[2]))
print(td["info_cost"].tolist())
try:
    never = InfoReader(["cost"], torch.Size([2]), window=3)
    for step in range(5):
        never({"x": np.zeros(2), "y": np.zeros(2)}, TensorDict(batch_size=[2]))
except ValueError as error:
    print(error)
"""
    out = run_python(code, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    first, second = out.stdout.strip().splitlines()
    assert first == "[0.0, 0.0]"
    assert "first 3 steps; the info keys it reports: ['x', 'y']" in second


def test_the_lock_is_released_when_a_store_is_done_with(tmp_path):
    store = RunStore(tmp_path)
    store.lock()
    with open(tmp_path / ".lock") as f, pytest.raises(BlockingIOError):
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    store.unlock()
    with open(tmp_path / ".lock") as f:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free again
    assert (tmp_path / ".lock").read_text() == str(os.getpid())
