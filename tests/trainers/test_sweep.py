from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tests.conftest import run_recipe
from torchrl_cmdp.io import Table

ROOT = Path(__file__).resolve().parents[2]


def _gridworld(*overrides, cwd):
    return run_recipe("gridworld", *overrides, cwd=cwd)


def test_joblib_multirun_resumes_and_redoes_incomplete_runs(tmp_path):
    sweep = tmp_path / "sweep"
    args = [
        "-m",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        "algorithm=smdpo,gda,cbp",
        "iterations=5",
        "seeds=[1,2]",
        "progress=false",
        "figure=false",
        f"hydra.sweep.dir={sweep}",
    ]
    first = _gridworld(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    runs = {p.name.split(",")[0].split("=")[1]: p for p in sweep.iterdir() if p.is_dir()}
    names = {f"algorithm={a},iterations=5,seeds=[1,2]" for a in ("smdpo", "gda", "cbp")}
    assert {p.name for p in runs.values()} == names
    for run in runs.values():
        assert (run / "complete.json").is_file() and len(Table.read_csv(run / "metrics.csv")) == 2 * 6
    stamps = {name: (run / "metrics.csv").stat().st_mtime_ns for name, run in runs.items()}
    # an interrupted gda run: its metrics were cut short and it never wrote its marker
    lines = (runs["gda"] / "metrics.csv").read_text().splitlines(keepends=True)
    (runs["gda"] / "metrics.csv").write_text("".join(lines[:4]))
    (runs["cbp"] / "complete.json").unlink()  # killed between the metrics and the marker
    second = _gridworld(*args[:2], "hydra.launcher.n_jobs=1", *args[3:], cwd=tmp_path)  # in process: the same jobs
    assert second.returncode == 0, second.stderr
    assert "complete for this configuration: skipped" in second.stdout + second.stderr
    assert (runs["smdpo"] / "metrics.csv").stat().st_mtime_ns == stamps["smdpo"]  # finished run left alone
    assert len(Table.read_csv(runs["gda"] / "metrics.csv")) == 2 * 6  # truncated file detected and redone
    assert (runs["cbp"] / "complete.json").is_file()  # a run without its marker is redone
    assert (runs["cbp"] / "metrics.csv").stat().st_mtime_ns != stamps["cbp"]


def test_submitit_local_launcher_runs_a_job(tmp_path):
    sweep = tmp_path / "sweep"
    proc = _gridworld(
        "-m",
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=5",
        "algorithm=gda",
        "iterations=3",
        "seeds=[1]",
        "progress=false",
        "figure=false",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    (run,) = [p for p in sweep.iterdir() if p.is_dir() and (p / "metrics.csv").exists()]
    assert len(Table.read_csv(run / "metrics.csv")) == 4


def test_sweep_configs_hold_the_seed_grids():
    config_dir = str(ROOT / "recipes" / "config" / "gridworld")
    with initialize_config_dir(config_dir=config_dir, version_base=None):
        for algorithm, size in (("smdpo", 180), ("gda", 25), ("cbp", 9)):
            cfg = compose(
                config_name="gridworld",
                overrides=["+sweep=model_based", f"algorithm={algorithm}"],
                return_hydra_config=True,
            )
            grid = OmegaConf.to_container(cfg.grid, resolve=True)
            n = 1
            for values in grid.values():
                n *= len(values)
            assert n == size
        cfg = compose(config_name="gridworld", overrides=["+sweep=model_based"], return_hydra_config=True)
        assert cfg.hydra.mode.name == "MULTIRUN" and cfg.hydra.sweeper.params["env.gamma"] == "0.9,0.8,0.7"
        cfg = compose(config_name="gridworld", overrides=["+sweep=model_free", "algorithm=smdpo"])
        assert cfg.estimator.name == "td" and len(cfg.seed_grids.smdpo.eta) == 5


@pytest.mark.slow
def test_report_at_small_scale(tmp_path):
    out = tmp_path / "out"
    # one process: the suite's workers fill the cores (jobs=2 runs in tests/reproduction/test_claims.py); shorter runs
    shorter = ("scale.model_based.iterations=100", "scale.model_free.iterations=20", "scale.cartpole.iterations=2")
    args = ("scale=small", *shorter, "jobs=1", "threads=1", f"root={tmp_path / 'runs'}", f"hydra.run.dir={out}")
    proc = run_recipe("report", *args, cwd=tmp_path, timeout=900)
    assert proc.returncode == 0, proc.stderr
    report = (out / "report.md").read_text()
    for title in ("Model-based gridworld (Table 1)", "Model-free gridworld (Table 2)", "CartPole with two constraints"):
        assert title in report
    # per algorithm: its selection row in each setting, then its rows per γ (3), per n (2) and CartPole's (1)
    assert report.count("| smdpo |") == 3 + 6 and report.count("| cbp |") == 3 + 6
    claims = report.split("## The paper's result claims")[1]
    assert claims.count("reproduced") == 10  # every claim of the paper's §5 has a row and a verdict
    for figure in (
        "figure1_gamma_0.9_0.8.png",
        "figure1_gamma_0.8_0.7.png",
        "figure2.png",
        "figure3.png",
        "figure4_ablation.png",
    ):
        assert figure in report and (out / figure).read_bytes()[:4] == b"\x89PNG"


def test_cartpole_sweep_configs_hold_the_seed_grids():
    config_dir = str(ROOT / "recipes" / "config" / "cartpole")
    with initialize_config_dir(config_dir=config_dir, version_base=None):
        for algorithm, size in (("smdpo", 5 * 5 * 5 * 3 * 3), ("gda", 16), ("cbp", 8)):
            cfg = compose(config_name="cartpole", overrides=[f"+sweep={algorithm}"], return_hydra_config=True)
            assert cfg.algorithm.name == algorithm and cfg.hydra.mode.name == "MULTIRUN"
            n = 1
            for values in cfg.hydra.sweeper.params.values():
                n *= len(str(values).split(","))
            assert n == size


@pytest.mark.slow
def test_a_cartpole_sweep_point_runs_through_the_sweep_config(tmp_path):
    sweep = tmp_path / "sweep"
    proc = run_recipe(
        "cartpole",
        "+sweep=cbp",
        "algorithm.dual.alpha=50.0",
        "iterations=2",
        "trajectories=2",
        "seeds=[1]",
        "progress=false",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    (run,) = [p for p in sweep.iterdir() if p.is_dir()]
    assert "algorithm.dual.alpha=50.0" in run.name and len(Table.read_csv(run / "metrics.csv")) == 2
