"""CartPole with two constraints: sMDPO, GDA or CBP with tile-coded linear policies (seed Table 3 / Figure 3).

python recipes/cartpole.py                              # sMDPO, Table-3 defaults, 5 seeds, T = 150, N = 50
python recipes/cartpole.py algorithm=cbp trajectories=20
python recipes/cartpole.py -m algorithm=smdpo,gda,cbp   # Hydra multirun, one job per algorithm
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_cmdp.trainers.experiments import ConfigError, cartpole_experiment, set_threads


@hydra.main(config_path="config/cartpole", config_name="cartpole", version_base=None)
def main(cfg: DictConfig) -> None:
    try:
        set_threads(cfg.threads)
        cartpole_experiment(OmegaConf.to_container(cfg, resolve=True), HydraConfig.get().runtime.output_dir)
    except ConfigError as err:
        sys.exit(f"cartpole: invalid configuration: {err}")


if __name__ == "__main__":
    main()
