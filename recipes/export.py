"""Export a seed's deterministic policy as a ``torch.export`` program that plain torch loads.

python recipes/export.py run_dir=outputs/safe_control/... seed=1            # → <run_dir>/policy_seed1.pt2
python recipes/export.py run_dir=D seed=1 policy=best_policy output=cheetah.pt2

Loading it needs torch alone (docs/conventions.md §export)::

    policy = torch.export.load("policy_seed1.pt2").module()
    action = policy(observation)   # float32 [batch, obs_dim] in, the deterministic actions out
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from reproduction.runs import ConfigError, run_job
from torchrl_cmdp.deploy.export import export_policy
from torchrl_cmdp.io.policy import PolicyFileError


def experiment(cfg: Mapping[str, Any], output_dir: Path) -> Path:
    try:
        path = export_policy(cfg["run_dir"], cfg["seed"], cfg["output"], policy=cfg["policy"])
    except (ValueError, PolicyFileError) as error:  # one line naming what is wrong
        raise ConfigError(str(error)) from error
    print(f"wrote {path}: torch.export.load(path).module()(observations) → deterministic actions")
    return path


@hydra.main(config_path="config/export", config_name="export", version_base=None)
def main(cfg: DictConfig) -> None:
    run_job("export", experiment, cfg)


if __name__ == "__main__":
    main()
