"""Model-based gridworld CMDP with sMDPO, GDA or CBP (paper's Table 1 / Figure 1).

python recipes/gridworld.py                                  # sMDPO, Table-1 defaults, 5 seeds, T = 1500
python recipes/gridworld.py algorithm=cbp env.gamma=0.8      # b follows gamma (docs/reference.md §2)
python recipes/gridworld.py grid='{eta:[0.1,1,10],inner_steps:[1,10]}'   # one batched sweep
python recipes/gridworld.py -m algorithm=smdpo,gda,cbp       # Hydra multirun, one job per algorithm
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from torchrl_cmdp.apps.experiments import gridworld_experiment, run_job
from torchrl_cmdp.launchers import exit_if_launcher_unavailable


@hydra.main(config_path="config/gridworld", config_name="gridworld", version_base=None)
def main(cfg: DictConfig) -> None:
    run_job("gridworld", gridworld_experiment, cfg)


if __name__ == "__main__":
    exit_if_launcher_unavailable("gridworld")
    main()
