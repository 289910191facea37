"""Experiment entry points behind the Hydra recipes: config in, run directory out."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

from torchrl_cmdp.analysis.store import RunStore
from torchrl_cmdp.analysis.tables import Table
from torchrl_cmdp.envs.gridworld import gridworld_model
from torchrl_cmdp.estimators.config import EstimatorConfig
from torchrl_cmdp.exact.lp import check_strictly_feasible
from torchrl_cmdp.trainers.primal_dual import TrainingDivergedError
from torchrl_cmdp.trainers.sweep import SweepResult, run_tabular_sweep

log = logging.getLogger(__name__)


class ConfigError(ValueError):
    """A configuration value is out of range or unknown; raised before any work starts."""


def run_job(name: str, experiment: Callable[[Mapping[str, Any], Path], Any], cfg: Any) -> Any:
    """The body of a Hydra recipe: set the threads, run ``experiment`` in the job's directory, and turn a
    :class:`ConfigError` into a one-line message and a non-zero exit instead of a traceback."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    try:
        set_threads(cfg.threads)
        return experiment(OmegaConf.to_container(cfg, resolve=True), Path(HydraConfig.get().runtime.output_dir))
    except ConfigError as err:
        sys.exit(f"{name}: invalid configuration: {err}")


def set_threads(threads: int) -> None:
    """Set torch's intra-op thread count deliberately (oversubscription costs up to 20×; TORCHRL_NOTES §9)."""
    if int(threads) != threads or threads < 1:
        raise ConfigError(f"threads must be an integer >= 1, got {threads}.")
    torch.set_num_threads(int(threads))


def _already_complete(cfg: Mapping[str, Any], store: RunStore) -> bool:
    if cfg.get("resume", True) and store.is_complete(cfg):
        log.info("%s is complete for this configuration: skipped (resume=false reruns it)", store.directory)
        return True
    return False


def gridworld_experiment(cfg: Mapping[str, Any], output_dir: str | Path) -> SweepResult | None:
    """Run the gridworld experiment described by ``cfg`` (model-based or, with ``estimator.name = "td"``,
    model-free) and write its run directory.

    Writes ``metrics.csv`` (one row per configuration × seed × iteration), ``policy.pt`` (final policies and
    multipliers), ``complete.json`` and, with ``cfg["figure"]``, ``figure.png``. A run that diverges writes what
    it had to ``metrics.partial.csv`` before raising. With ``cfg["resume"]`` (default) a directory that already
    holds the complete results of the same configuration is left alone and ``None`` is returned.
    """
    output_dir = Path(output_dir)
    store = RunStore(output_dir)
    if _already_complete(cfg, store):
        return None
    algorithm_cfg = dict(cfg["algorithm"])
    name = algorithm_cfg.pop("name")
    env_cfg = cfg["env"]
    try:
        threshold = env_cfg.get("threshold")
        if threshold is not None and not isinstance(threshold, (int, float)):
            threshold = [float(b) for b in threshold]
        model = gridworld_model(env_cfg["gamma"], threshold, bool(env_cfg.get("extra_constraints", False)))
        check_strictly_feasible(model)
        grid = {k: list(v) for k, v in dict(cfg.get("grid") or {}).items()}
        estimator_cfg = dict(cfg.get("estimator") or {"name": "exact"})
        if estimator_cfg.get("name") == "td":
            estimator_cfg["n_samples"] = cfg.get("n_samples", EstimatorConfig.n_samples)
        sweep_kwargs = dict(
            estimator=EstimatorConfig(**estimator_cfg),
            seeds=list(cfg["seeds"]),
            iterations=cfg["iterations"],
            hyperparameters=algorithm_cfg,
            grid=grid,
            multiplier_timing=cfg.get("multiplier_timing", "current"),
            max_multiplier=cfg.get("max_multiplier"),
            log_every=cfg.get("log_every", 1),
            progress=bool(cfg.get("progress", True)),
        )
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from err

    try:
        result = run_tabular_sweep(model, name, **sweep_kwargs)
    except TrainingDivergedError as err:
        path = err.table.write_csv(output_dir / "metrics.partial.csv")
        log.error("run diverged; the iterations before it are in %s", path)
        raise
    except ValueError as err:  # validation inside the builders happens before any iteration runs
        raise ConfigError(str(err)) from err

    output_dir.mkdir(parents=True, exist_ok=True)
    torch.save(result.state_dict(), output_dir / "policy.pt")
    if cfg.get("figure", True):
        from torchrl_cmdp.analysis.figures import gridworld_figure

        gridworld_figure([result.table], output_dir / "figure.png")
    log.info("wrote %s", store.write(result.table, cfg))
    return result


def cartpole_experiment(cfg: Mapping[str, Any], output_dir: str | Path) -> Table | None:
    """Run the CartPole experiment described by ``cfg``; writes ``metrics.csv``, ``policy.pt``, ``complete.json``
    and ``figure.png`` (skipped, returning ``None``, when the directory already holds this run complete)."""
    from torchrl_cmdp.trainers.cartpole import CartPolePrimalDualTrainer
    from torchrl_cmdp.transforms.tile_coding import TileCoder

    output_dir = Path(output_dir)
    store = RunStore(output_dir)
    if _already_complete(cfg, store):
        return None
    algorithm_cfg = dict(cfg["algorithm"])
    name = algorithm_cfg.pop("name")
    try:
        tile_coding = dict(cfg.get("tile_coding") or {})
        unknown = set(tile_coding) - {"n_tilings", "tiles", "table_size"}
        if unknown:
            raise ValueError(f"unknown tile_coding key(s) {sorted(unknown)}; accepted: n_tilings, tiles, table_size.")
        coder = TileCoder(**tile_coding)
        trainer = CartPolePrimalDualTrainer(
            name,
            list(cfg["seeds"]),
            cfg.get("trajectories", 50),
            algorithm_cfg,
            gamma=cfg.get("gamma", 0.99),
            constraint_form=cfg.get("constraint_form", "utility"),
            ridge=cfg.get("ridge", 0.0),
            max_multiplier=cfg.get("max_multiplier", 140.0),
            coder=coder,
            progress=bool(cfg.get("progress", True)),
        )
        iterations = cfg.get("iterations", 150)
        if int(iterations) != iterations or iterations < 1:
            raise ValueError(f"iterations must be an integer >= 1, got {iterations}.")
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from err
    table = trainer.train(int(iterations))
    output_dir.mkdir(parents=True, exist_ok=True)
    torch.save(
        {"policy": trainer.policy.state_dict(), "multiplier": trainer.multiplier.state_dict(), "seeds": trainer.seeds},
        output_dir / "policy.pt",
    )
    if cfg.get("figure", True):
        from torchrl_cmdp.analysis.figures import cartpole_figure

        cartpole_figure([table], output_dir / "figure.png")
    log.info("wrote %s", store.write(table, cfg))
    return table
