"""Run (or reuse) the sweeps at a chosen scale and write report.md with the paper's tables and figures.

python recipes/report.py scale=small      # a check in seconds
python recipes/report.py scale=tables     # the paper's selected configurations and claims: minutes on 2 cores
python recipes/report.py scale=paper      # the paper's grids (model-free and CartPole parts: a cluster)

The runs are those of the gridworld and CartPole recipes beside this file (their ``experiment`` functions),
each configuration starting from that recipe's YAML defaults.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import cartpole
import gridworld
import hydra
from omegaconf import DictConfig

from reproduction.launchers import exit_if_launcher_unavailable
from reproduction.report import Recipe, ReportRunsFailed, build_report
from reproduction.runs import ConfigError, recipe_defaults, run_job
from torchrl_cmdp.utils import check_count

CONFIG = Path(__file__).resolve().parent / "config"


def recipes() -> dict[str, Recipe]:
    """The recipes the report runs, with their YAML defaults."""
    return {
        name: Recipe(module.experiment, recipe_defaults(CONFIG / name / f"{name}.yaml"))
        for name, module in (("gridworld", gridworld), ("cartpole", cartpole))
    }


def report(cfg: dict, output_dir) -> None:
    try:
        jobs = check_count(cfg["jobs"] if cfg["jobs"] is not None else os.cpu_count() or 1, "jobs")
    except ValueError as err:
        raise ConfigError(str(err)) from err
    try:
        path = build_report(cfg["scale"], cfg["root"], output_dir, recipes(), jobs, cfg["threads"], cfg["progress"])
    except ReportRunsFailed as err:  # the other runs are complete in the store; a re-run redoes these
        sys.exit(f"report: {err}")
    print(f"wrote {path}")


@hydra.main(config_path="config/report", config_name="report", version_base=None)
def main(cfg: DictConfig) -> None:
    run_job("report", report, cfg)


if __name__ == "__main__":
    exit_if_launcher_unavailable("report")
    main()
