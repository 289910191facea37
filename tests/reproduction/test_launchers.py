"""Launcher checks before Hydra starts: missing Ray extra, unreachable or absent cluster (one line, seconds)."""

import importlib.util

import pytest

from reproduction import launchers
from tests.conftest import run_recipe


def test_no_check_for_the_other_launchers():
    assert launchers.check_launcher(["-m", "hydra/launcher=joblib", "iterations=2"]) is None
    assert launchers.check_launcher(["iterations=2"]) is None


def test_ray_launcher_without_the_extra_names_it(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if "ray" in name else real(name, *a))
    message = launchers.check_launcher(["-m", "hydra/launcher=ray"])
    assert message == "hydra/launcher=ray needs the Ray extra (hydra-ray-launcher and ray): pip install -e '.[ray]'"


@pytest.mark.slow
def test_an_address_nobody_listens_on_is_refused_with_one_line(tmp_path):
    pytest.importorskip("ray")  # with the extra present, the check reaches the address
    proc = run_recipe(  # a check that hung would hit the subprocess timeout, an error (no wall-clock assertion)
        "gridworld",
        "-m",
        "hydra/launcher=ray_cluster",
        "hydra.launcher.ray.init.address=127.0.0.1:1",
        "iterations=2",
        cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "gridworld: cannot reach the Ray cluster at hydra.launcher.ray.init.address=127.0.0.1:1" in proc.stderr


def test_auto_address_needs_a_started_cluster(monkeypatch, tmp_path):
    pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))  # no `ray start` recorded here
    assert "no Ray cluster runs on this machine" in launchers.check_launcher(["-m", "hydra/launcher=ray_cluster"])
    (tmp_path / "ray_current_cluster").write_text("127.0.0.1:1")  # recorded, but gone
    assert "cannot reach the Ray cluster" in launchers.check_launcher(["-m", "hydra/launcher=ray_cluster"])


@pytest.mark.slow
def test_ray_collector_at_an_address_nobody_listens_on_is_refused(tmp_path):
    pytest.importorskip("ray")
    proc = run_recipe(
        "safe_control",
        "collector.kind=ray",
        "collector.workers=2",
        "collector.ray_address=127.0.0.1:1",
        "iterations=1",
        f"hydra.run.dir={tmp_path}/r",
        cwd=tmp_path,
    )
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "cannot reach the Ray cluster at collector.ray_address=127.0.0.1:1" in proc.stderr
