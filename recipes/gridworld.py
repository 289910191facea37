"""Gridworld CMDP with sMDPO, GDA or CBP, model-based (paper's Table 1 / Figure 1) or model-free (Table 2 / Figure 2).

python recipes/gridworld.py                                  # sMDPO, Table-1 defaults, 5 seeds, T = 1500
python recipes/gridworld.py algorithm=cbp env.gamma=0.8      # b follows gamma (docs/reference.md §2)
python recipes/gridworld.py estimator=td n_samples=1000      # model-free: TD estimates (Table 2)
python recipes/gridworld.py grid='{eta:[0.1,1,10],inner_steps:[1,10]}'   # one batched sweep
python recipes/gridworld.py -m algorithm=smdpo,gda,cbp       # Hydra multirun, one job per algorithm

Reads top to bottom: the loop of one batched group (``train``: evaluate π_t → dual step → primal step, every
configuration × seed of the group at once, docs/reference.md §5) → the run directory → the CMDP and its LP check →
the estimator → the sweep (one tabular primal-dual trainer per structural group, each run by ``train``) → metrics,
policies and the figure.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig
from tqdm.auto import tqdm

from reproduction.launchers import exit_if_launcher_unavailable
from reproduction.runs import ConfigError, already_complete, finish_run, preflight, run_job, start_run, write_partial
from torchrl_cmdp.envs.gridworld import gridworld_model
from torchrl_cmdp.estimators.config import EstimatorConfig
from torchrl_cmdp.exact.lp import check_strictly_feasible
from torchrl_cmdp.io.loggers import MetricsLogger
from torchrl_cmdp.io.store import RunStore
from torchrl_cmdp.trainers.primal_dual import TabularPrimalDualTrainer
from torchrl_cmdp.trainers.sweep import SweepResult, run_tabular_sweep
from torchrl_cmdp.utils import check_count, check_number, check_seeds


def train(
    trainer: TabularPrimalDualTrainer, start: int, iterations: int, save: Callable[[int], None], description: str
) -> None:
    """One group's iterations ``start … T``, every configuration × seed of the group at once (docs/reference.md §5;
    the library's ``trainers.primal_dual.iterate``); ``save(t)`` writes the checkpoint of iteration ``t`` when due."""
    for t in tqdm(range(start, iterations + 1), desc=description, disable=not trainer.progress):
        probs, estimates, truth = trainer.estimate(t)  # π_t; Q̂ and Ĵ (exact or TD); the true J from the model
        lam = trainer.multiplier.value.clone()  # λ_t
        trainer.record(estimates, truth, lam)  # row t: J_r, J_c, OG, CV, λ_t, Ĵ_r, Ĵ_c
        if t < iterations:  # π_T is evaluated, not updated
            trainer.dual_step(estimates)  # λ_{t+1} from Ĵ_c by the multiplier's rule, projected onto [0, λ_max]
            trainer.primal_step(probs, estimates, lam)  # Q_L with λ_t (the reference code) or λ_{t+1}; the update
            save(t + 1)


def experiment(cfg: Mapping[str, Any], run_dir: str | Path) -> SweepResult | None:
    """Run the gridworld experiment of ``cfg`` in ``run_dir``: ``metrics.csv`` (one row per configuration × seed
    × iteration; a diverged entry's rows end before it diverged), ``policy.pt`` (final policies and
    multipliers), ``complete.json`` and ``figure.png``. A directory that already holds this run complete is left
    alone (``None``); ``checkpoint_every = k`` saves the whole state every ``k`` iterations and a re-launch
    continues from it; a failed run leaves ``metrics.partial.csv``."""
    store = RunStore(run_dir)
    if already_complete(cfg, store):
        return None

    # the problem, the estimator and the sweep's settings: every value is checked, naming its parameter
    try:
        hyperparameters = dict(cfg["algorithm"])
        name = hyperparameters.pop("name")
        env = cfg["env"]
        model = gridworld_model(
            check_number(env["gamma"], "env.gamma", low=0.0, high=1.0, low_inclusive=False, high_inclusive=False),
            threshold(env["threshold"]),
            bool(env["extra_constraints"]),
        )
        check_strictly_feasible(model)  # b must be strictly inside what the best policy reaches
        estimator = dict(cfg["estimator"])
        if estimator["name"] == "td":
            estimator["n_samples"] = cfg["n_samples"]  # checked by EstimatorConfig
            estimator["workers"] = os.cpu_count() if cfg["workers"] is None else check_count(cfg["workers"], "workers")
        estimator = EstimatorConfig(**estimator)
        max_multiplier = cfg["max_multiplier"]  # None: 2U from the LP
        settings = dict(
            estimator=estimator,
            seeds=check_seeds(cfg["seeds"]),
            iterations=check_count(cfg["iterations"], "iterations"),
            hyperparameters=hyperparameters,
            grid=grid(cfg["grid"]),
            multiplier_timing=cfg["multiplier_timing"],
            max_multiplier=None
            if max_multiplier is None
            else check_number(max_multiplier, "max_multiplier", low=0.0, low_inclusive=False),
            initial_multiplier=check_number(cfg["initial_multiplier"], "initial_multiplier", low=0.0),
            log_every=check_count(cfg["log_every"], "log_every"),
            progress=bool(cfg["progress"]),
        )
        id_columns = ("seed", *settings["grid"])  # a grid's configurations apart
        logger = MetricsLogger(cfg["logger"], store.directory, f"gridworld_{name}", id_columns=id_columns)
        checkpoints = start_run(cfg, store)
        if checkpoints.enabled and estimator.name == "td" and estimator.sampler != "generative":
            raise ValueError(
                "checkpoint_every needs estimator.sampler=generative (the collector's environment state is not saved); "
                "use checkpoint_every=0."
            )
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from err

    # the sweep: estimate → dual step → Lagrangian Q → primal step, every configuration × seed batched
    try:
        result = run_tabular_sweep(model, name, **settings, checkpoints=checkpoints, loop=train)
    except BaseException as err:
        write_partial(store, getattr(err, "partial_table", None))
        if isinstance(err, ValueError) and not hasattr(err, "partial_table"):  # validation before any iteration
            raise ConfigError(str(err)) from err
        raise

    def figure(path: Path) -> None:
        from reproduction.figures import gridworld_figure

        gridworld_figure([result.table], path)

    entries = len(result.configs) * len(result.seeds)
    policies = {"kind": "tabular", "seeds": result.seeds, "state": result.state_dict()}
    finish_run(store, cfg, result.table, policies, result.diverged, entries, figure)
    # TorchRL's logger beside metrics.csv (logger=tensorboard|wandb|mlflow): each (configuration, seed)'s rows
    columns = {k: result.table[k].tolist() for k in result.table.names}
    logger.log({k: v[i] for k, v in columns.items()} for i in range(len(result.table)))
    logger.flush()
    return result


def threshold(value: object) -> float | list[float] | None:
    """``env.threshold``: ``None`` (the reference code's b for γ), a number, or one per constraint."""
    if value is None:
        return None
    name = "env.threshold (a number, or a list with one per constraint)"
    if isinstance(value, (list, tuple)):
        return [check_number(b, name) for b in value]
    return check_number(value, name)


def grid(value: object) -> dict[str, list]:
    """``grid``: ``{hyperparameter: [values]}`` or ``None``."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"grid must be a mapping {{hyperparameter: [values]}}, got {value!r}.")
    return {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in value.items()}


@hydra.main(config_path="config/gridworld", config_name="gridworld", version_base=None)
def main(cfg: DictConfig) -> None:
    run_job("gridworld", experiment, cfg)


if __name__ == "__main__":
    exit_if_launcher_unavailable("gridworld")
    preflight("gridworld")
    main()
