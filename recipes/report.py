"""Run (or reuse) the sweeps at a chosen scale and write report.md with the seed's tables and figures.

python recipes/report.py scale=small      # a laptop check
python recipes/report.py scale=paper      # the seed's grids (model-free and CartPole parts: a cluster)
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_cmdp.analysis.report import build_report
from torchrl_cmdp.trainers.experiments import ConfigError, set_threads


@hydra.main(config_path="config/report", config_name="report", version_base=None)
def main(cfg: DictConfig) -> None:
    try:
        set_threads(cfg.threads)
        cfg = OmegaConf.to_container(cfg, resolve=True)
        path = build_report(cfg["scale"], cfg["root"], HydraConfig.get().runtime.output_dir)
    except ConfigError as err:
        sys.exit(f"report: invalid configuration: {err}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
