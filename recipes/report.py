"""Run (or reuse) the sweeps at a chosen scale and write report.md with the paper's tables and figures.

python recipes/report.py scale=small      # a laptop check
python recipes/report.py scale=paper      # the paper's grids (model-free and CartPole parts: a cluster)
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from torchrl_cmdp.apps.experiments import run_job
from torchrl_cmdp.apps.report import build_report
from torchrl_cmdp.launchers import exit_if_launcher_unavailable


def report(cfg: dict, output_dir) -> None:
    print(f"wrote {build_report(cfg['scale'], cfg['root'], output_dir)}")


@hydra.main(config_path="config/report", config_name="report", version_base=None)
def main(cfg: DictConfig) -> None:
    run_job("report", report, cfg)


if __name__ == "__main__":
    exit_if_launcher_unavailable("report")
    main()
