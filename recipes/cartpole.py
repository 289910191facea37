"""CartPole with two constraints: sMDPO, GDA or CBP with tile-coded linear policies (paper's Table 3 / Figure 3).

python recipes/cartpole.py                              # sMDPO, Table-3 defaults, 5 seeds, T = 150, N = 50
python recipes/cartpole.py algorithm=cbp trajectories=20
python recipes/cartpole.py -m algorithm=smdpo,gda,cbp   # Hydra multirun, one job per algorithm
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from torchrl_cmdp.apps.experiments import cartpole_experiment, run_job
from torchrl_cmdp.launchers import exit_if_launcher_unavailable


@hydra.main(config_path="config/cartpole", config_name="cartpole", version_base=None)
def main(cfg: DictConfig) -> None:
    run_job("cartpole", cartpole_experiment, cfg)


if __name__ == "__main__":
    exit_if_launcher_unavailable("cartpole")
    main()
