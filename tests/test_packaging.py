"""Packaging: ``python -m build`` makes a wheel and an sdist, and the wheel installed into a fresh venv (not
editable; its dependencies the machine's) runs the main job with the presets it ships."""

import json
import shutil
import subprocess
import sys
import zipfile

import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.slow


def test_the_wheel_runs_the_main_job_in_a_fresh_venv(tmp_path):
    dist = tmp_path / "dist"
    built = subprocess.run(
        [sys.executable, "-m", "build", "--no-isolation", "--outdir", str(dist), str(ROOT)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert built.returncode == 0, built.stderr[-2000:]
    wheel = next(dist.glob("torchrl_cmdp-*.whl"))
    assert next(dist.glob("torchrl_cmdp-*.tar.gz"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "torchrl_cmdp/conf/hyperparameters/gridworld_smdpo_exact.yaml" in names
    assert any(n.endswith("LICENSE") for n in names)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    subprocess.run([python, "-m", "pip", "install", "--no-deps", "-q", str(wheel)], check=True, timeout=300)
    work = tmp_path / "work"
    shutil.copytree(ROOT / "recipes", work / "recipes")  # the recipes alone: the library is the wheel's
    where = subprocess.run(
        [python, "-c", "import torchrl_cmdp; print(torchrl_cmdp.__file__)"], capture_output=True, text=True, cwd=work
    )
    assert where.stdout.startswith(str(venv)), where.stdout
    out = work / "out"
    run = subprocess.run(
        [python, "recipes/gridworld.py", "iterations=20", "progress=false", f"hydra.run.dir={out}"],
        capture_output=True, text=True, cwd=work, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    assert json.loads((out / "complete.json").read_text())["rows"] == 5 * 21  # 5 seeds × iterations 0–20
