"""CartPole with two constraints: sMDPO, GDA or CBP with tile-coded linear policies (paper's Table 3 / Figure 3).

python recipes/cartpole.py                              # sMDPO, Table-3 defaults, 5 seeds, T = 150, N = 50
python recipes/cartpole.py algorithm=cbp trajectories=20
python recipes/cartpole.py -m algorithm=smdpo,gda,cbp   # Hydra multirun, one job per algorithm

Reads top to bottom: the run directory → env, tile coder, the algorithm's parts and the estimator, assembled
into the on-policy trainer → the loop → metrics, policies and the figure (docs/reference.md §3–§6).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig
from tqdm.auto import tqdm

from reproduction.launchers import exit_if_launcher_unavailable
from reproduction.runs import ConfigError, already_complete, finish_run, run_job, start_run, write_partial
from torchrl_cmdp.algorithms import check_hyperparameters
from torchrl_cmdp.io.checkpoint import Checkpoints, MetricsCSV
from torchrl_cmdp.io.store import RunStore
from torchrl_cmdp.io.tables import Table
from torchrl_cmdp.trainers.cartpole import CARTPOLE_METRICS, cartpole_trainer
from torchrl_cmdp.transforms.tile_coding import TileCoder
from torchrl_cmdp.utils import check_count, check_number, check_seeds


def experiment(cfg: Mapping[str, Any], run_dir: str | Path) -> Table | None:
    """Run the CartPole experiment of ``cfg`` in ``run_dir``: ``metrics.csv`` (one row per seed and iteration; a
    diverged seed's rows end before it diverged), ``policy.pt``, ``complete.json`` and ``figure.png``. A directory
    that already holds this run complete is left alone (``None``); ``checkpoint_every = k`` saves the whole state
    every ``k`` iterations and a re-launch continues from it; a failed run leaves ``metrics.partial.csv``."""
    store = RunStore(run_dir)
    if already_complete(cfg, store):
        return None

    # the parts: every value is checked, naming its parameter, before anything runs
    try:
        overrides = dict(cfg["algorithm"])
        name = overrides.pop("name")
        hyperparameters = check_hyperparameters(name, overrides, setting="cartpole")  # Table 3's, overridden
        seeds = check_seeds(cfg["seeds"])
        trajectories = check_count(cfg["trajectories"], "trajectories")
        tile_coding = dict(cfg["tile_coding"])
        unknown = set(tile_coding) - {"n_tilings", "tiles", "table_size"}
        if unknown:
            raise ValueError(f"unknown tile_coding key(s) {sorted(unknown)}; accepted: n_tilings, tiles, table_size.")
        trainer = cartpole_trainer(
            name,
            seeds,
            trajectories,
            hyperparameters,
            gamma=check_number(cfg["gamma"], "gamma", low=0.0, high=1.0, low_inclusive=False, high_inclusive=False),
            constraint_form=cfg["constraint_form"],
            ridge=check_number(cfg["ridge"], "ridge", low=0.0),
            max_multiplier=check_number(cfg["max_multiplier"], "max_multiplier", low=0.0, low_inclusive=False),
            coder=TileCoder(**tile_coding),
            initial_multiplier=check_number(cfg["initial_multiplier"], "initial_multiplier", low=0.0),
        )
        iterations = check_count(cfg["iterations"], "iterations")
        checkpoints = Checkpoints(*start_run(cfg, store))
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from err

    # the loop: collect → LSTDQ and Monte-Carlo returns → dual step → primal step, every seed at once
    metrics = MetricsCSV(
        None, {**hyperparameters, "trajectories": trajectories}, [{"algorithm": name, "seed": s} for s in seeds]
    )
    start = checkpoints.resume(trainer, metrics)
    try:
        for t in tqdm(range(start, iterations), desc=f"cartpole {name}", disable=not cfg["progress"]):
            metrics.append(t, trainer.step(t).select(*CARTPOLE_METRICS), keep=trainer.alive)
            checkpoints.after(t + 1, trainer, metrics)
    except BaseException:
        write_partial(store, metrics.table())
        raise
    finally:
        trainer.shutdown()

    table = metrics.table()
    diverged = [
        {"config": hyperparameters, "seed": seeds[b], "iteration": int(trainer.diverged_at[b])}
        for b in (~trainer.alive).nonzero().flatten().tolist()
    ]
    policies = {"actor": trainer.actor.state_dict(), "multiplier": trainer.multiplier.state_dict(), "seeds": seeds}

    def figure(path: Path) -> None:
        from reproduction.figures import cartpole_figure

        cartpole_figure([table], path)

    finish_run(store, cfg, table, policies, diverged, len(seeds), figure)
    return table


@hydra.main(config_path="config/cartpole", config_name="cartpole", version_base=None)
def main(cfg: DictConfig) -> None:
    run_job("cartpole", experiment, cfg)


if __name__ == "__main__":
    exit_if_launcher_unavailable("cartpole")
    main()
