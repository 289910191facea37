"""Experiment entry points behind the Hydra recipes: config in, run directory out."""

from __future__ import annotations

import functools
import logging
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from torchrl_cmdp.envs.gridworld import gridworld_model
from torchrl_cmdp.estimators.config import EstimatorConfig
from torchrl_cmdp.exact.lp import check_strictly_feasible
from torchrl_cmdp.io.checkpoint import load_checkpoint, save_checkpoint
from torchrl_cmdp.io.store import RunDirectoryConflict, RunStore
from torchrl_cmdp.io.tables import Table
from torchrl_cmdp.launchers import JOB_ERROR, exit_with_sweep, record_job_failure
from torchrl_cmdp.trainers.primal_dual import TrainingDivergedError
from torchrl_cmdp.trainers.sweep import SweepResult, run_tabular_sweep
from torchrl_cmdp.utils import check_count, check_number, check_seeds

log = logging.getLogger(__name__)


class ConfigError(ValueError):
    """A configuration value is out of range or unknown; raised before any work starts."""


def run_job(name: str, experiment: Callable[[Mapping[str, Any], Path], Any], cfg: Any) -> Any:
    """The body of a Hydra recipe: set the threads and run ``experiment`` in the job's directory.

    A single run turns a :class:`ConfigError` into a one-line message and a non-zero exit. Inside a multirun
    every failure stays the job's own (docs/conventions.md §sweeps): it is logged, recorded in the job's
    ``job_error.txt`` and the sweep goes on; :class:`~torchrl_cmdp.launchers.SweepSummary` names the failed jobs
    at the end and makes the sweep exit non-zero. A launcher's worker process also stops when the process that
    launched the sweep dies (:func:`~torchrl_cmdp.launchers.exit_with_sweep`).
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import OmegaConf

    hydra_cfg = HydraConfig.get()
    output_dir = Path(hydra_cfg.runtime.output_dir)
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    if multirun:
        exit_with_sweep()
        (output_dir / JOB_ERROR).unlink(missing_ok=True)  # a re-run sweep judges this job afresh
    try:
        set_threads(cfg.threads)
        return experiment(OmegaConf.to_container(cfg, resolve=True), output_dir)
    except (ConfigError, RunDirectoryConflict) as err:
        if not multirun:
            sys.exit(f"{name}: invalid configuration: {err}")
        log.error("invalid configuration: %s", err)
        record_job_failure(output_dir, f"invalid configuration: {err}")
    except TrainingDivergedError as err:
        if not multirun:
            sys.exit(f"{name}: {err}")
        log.error("%s", err)
        record_job_failure(output_dir, str(err))
    except Exception as err:
        if not multirun:
            raise
        log.exception("job failed")
        record_job_failure(output_dir, f"{type(err).__name__}: {err}")
    return None


def set_threads(threads: object) -> None:
    """Set torch's intra-op thread count deliberately (oversubscription costs up to 20×; docs/conventions.md
    §threads)."""
    try:
        torch.set_num_threads(check_count(threads, "threads"))
    except ValueError as err:
        raise ConfigError(str(err)) from err


def _already_complete(cfg: Mapping[str, Any], store: RunStore) -> bool:
    if cfg.get("resume", True) and store.is_complete(cfg):
        log.info("%s is complete for this configuration: skipped (resume=false reruns it)", store.directory)
        return True
    return False


def _start(cfg: Mapping[str, Any], store: RunStore) -> tuple[Path | None, int]:
    """Claim the run directory; return the checkpoint to resume from/write to (``None``: no checkpoints) and the
    checkpoint period."""
    store.claim(cfg)
    every = check_count(cfg.get("checkpoint_every", 0), "checkpoint_every", minimum=0)
    path = store.directory / "checkpoint.pt"
    if not cfg.get("resume", True):
        path.unlink(missing_ok=True)
    elif path.is_file():
        log.info("resuming from %s", path)
    return (path if every else None), every


def _finish(
    store: RunStore,
    cfg: Mapping[str, Any],
    table: Table,
    state: Mapping[str, Any],
    diverged: list[dict[str, Any]],
    entries: int,
    figure: Callable[[Path], None],
) -> None:
    """Write the policies, the metrics and the completion marker, then the figure (so a failing figure never
    costs the metrics); a diverged entry is a warning, every entry diverged an error."""
    torch.save(dict(state), store.directory / "policy.pt")
    log.info("wrote %s", store.write(table, cfg, diverged=diverged))
    (store.directory / "checkpoint.pt").unlink(missing_ok=True)
    for entry in diverged:
        log.warning(
            "diverged (rows end before it): %s seed %s at iteration %s",
            entry["config"],
            entry["seed"],
            entry["iteration"],
        )
    if cfg.get("figure", True):
        figure(store.directory / "figure.png")
    if len(diverged) == entries:
        raise TrainingDivergedError(
            f"every run diverged; the iterations before it are in {store.metrics_path}.", TensorDict()
        )


def _write_partial(store: RunStore, err: BaseException) -> None:
    table = getattr(err, "partial_table", None)
    if table is not None and len(table):
        log.error(
            "run failed; the iterations computed before it are in %s",
            table.write_csv(store.directory / "metrics.partial.csv"),
        )


def _threshold(value: object) -> float | list[float] | None:
    if value is None:
        return None
    name = "env.threshold (a number, or a list with one per constraint)"
    if isinstance(value, (list, tuple)):
        return [check_number(b, name) for b in value]
    return check_number(value, name)


def _grid(value: object) -> dict[str, list]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"grid must be a mapping {{hyperparameter: [values]}}, got {value!r}.")
    return {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in value.items()}


def gridworld_experiment(cfg: Mapping[str, Any], output_dir: str | Path) -> SweepResult | None:
    """Run the gridworld experiment described by ``cfg`` (model-based or, with ``estimator.name = "td"``,
    model-free) and write its run directory.

    Writes ``metrics.csv`` (one row per configuration × seed × iteration; a diverged entry's rows end before
    it diverged), ``policy.pt`` (final policies and multipliers), ``complete.json`` and, with ``cfg["figure"]``,
    ``figure.png``. With ``checkpoint_every = k`` the whole state is saved to ``checkpoint.pt`` every ``k``
    iterations and a re-launch with ``resume=true`` continues from it; a run that fails otherwise writes what
    it had to ``metrics.partial.csv``. With ``cfg["resume"]`` (default) a directory that already holds the
    complete results of the same configuration is left alone and ``None`` is returned.
    """
    output_dir = Path(output_dir)
    store = RunStore(output_dir)
    if _already_complete(cfg, store):
        return None
    try:
        algorithm_cfg = dict(cfg["algorithm"])
        name = algorithm_cfg.pop("name")
        env_cfg = cfg["env"]
        model = gridworld_model(
            check_number(env_cfg["gamma"], "env.gamma", low=0.0, high=1.0, low_inclusive=False, high_inclusive=False),
            _threshold(env_cfg.get("threshold")),
            bool(env_cfg.get("extra_constraints", False)),
        )
        check_strictly_feasible(model)
        estimator_cfg = dict(cfg.get("estimator") or {"name": "exact"})
        if estimator_cfg.get("name") == "td":
            estimator_cfg["n_samples"] = check_count(cfg.get("n_samples", EstimatorConfig.n_samples), "n_samples")
            workers = cfg.get("workers")
            estimator_cfg["workers"] = check_count(workers, "workers") if workers is not None else os.cpu_count()
        estimator = EstimatorConfig(**estimator_cfg)
        max_multiplier = cfg.get("max_multiplier")
        sweep_kwargs = dict(
            estimator=estimator,
            seeds=check_seeds(cfg["seeds"]),
            iterations=check_count(cfg["iterations"], "iterations"),
            hyperparameters=algorithm_cfg,
            grid=_grid(cfg.get("grid")),
            multiplier_timing=cfg.get("multiplier_timing", "current"),
            max_multiplier=None
            if max_multiplier is None
            else check_number(max_multiplier, "max_multiplier", low=0.0, low_inclusive=False),
            initial_multiplier=check_number(cfg.get("initial_multiplier", 1.0), "initial_multiplier", low=0.0),
            log_every=check_count(cfg.get("log_every", 1), "log_every"),
            progress=bool(cfg.get("progress", True)),
        )
        checkpoint, checkpoint_every = _start(cfg, store)
        if checkpoint is not None and estimator.name == "td" and estimator.sampler != "generative":
            raise ValueError(
                "checkpoint_every needs estimator.sampler=generative (the collector's environment state is not saved); "
                "use checkpoint_every=0."
            )
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from err

    try:
        result = run_tabular_sweep(
            model, name, **sweep_kwargs, checkpoint_path=checkpoint, checkpoint_every=checkpoint_every
        )
    except BaseException as err:
        _write_partial(store, err)
        if isinstance(err, ValueError) and not hasattr(err, "partial_table"):  # validation before any iteration
            raise ConfigError(str(err)) from err
        raise

    def figure(path: Path) -> None:
        from torchrl_cmdp.analysis.figures import gridworld_figure

        gridworld_figure([result.table], path)

    _finish(
        store, cfg, result.table, result.state_dict(), result.diverged, len(result.configs) * len(result.seeds), figure
    )
    return result


def cartpole_experiment(cfg: Mapping[str, Any], output_dir: str | Path) -> Table | None:
    """Run the CartPole experiment described by ``cfg``; writes ``metrics.csv``, ``policy.pt``, ``complete.json``
    and ``figure.png`` (skipped, returning ``None``, when the directory already holds this run complete). With
    ``checkpoint_every = k`` the whole state is saved every ``k`` iterations and ``resume=true`` continues it."""
    from torchrl_cmdp.trainers.cartpole import CartPolePrimalDualTrainer
    from torchrl_cmdp.transforms.tile_coding import TileCoder

    output_dir = Path(output_dir)
    store = RunStore(output_dir)
    if _already_complete(cfg, store):
        return None
    try:
        algorithm_cfg = dict(cfg["algorithm"])
        name = algorithm_cfg.pop("name")
        tile_coding = dict(cfg.get("tile_coding") or {})
        unknown = set(tile_coding) - {"n_tilings", "tiles", "table_size"}
        if unknown:
            raise ValueError(f"unknown tile_coding key(s) {sorted(unknown)}; accepted: n_tilings, tiles, table_size.")
        coder = TileCoder(**tile_coding)
        trainer = CartPolePrimalDualTrainer(
            name,
            check_seeds(cfg["seeds"]),
            check_count(cfg.get("trajectories", 50), "trajectories"),
            algorithm_cfg,
            gamma=check_number(
                cfg.get("gamma", 0.99), "gamma", low=0.0, high=1.0, low_inclusive=False, high_inclusive=False
            ),
            constraint_form=cfg.get("constraint_form", "utility"),
            ridge=check_number(cfg.get("ridge", 0.0), "ridge", low=0.0),
            max_multiplier=check_number(
                cfg.get("max_multiplier", 140.0), "max_multiplier", low=0.0, low_inclusive=False
            ),
            coder=coder,
            progress=bool(cfg.get("progress", True)),
            initial_multiplier=check_number(cfg.get("initial_multiplier", 1.0), "initial_multiplier", low=0.0),
        )
        iterations = check_count(cfg.get("iterations", 150), "iterations")
        checkpoint, checkpoint_every = _start(cfg, store)
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from err
    if checkpoint is not None and checkpoint.is_file():
        trainer.load_state_dict(load_checkpoint(checkpoint))
    try:
        table = trainer.train(
            iterations,
            checkpoint=None if checkpoint is None else functools.partial(save_checkpoint, checkpoint),
            checkpoint_every=checkpoint_every,
        )
    except BaseException as err:
        err.partial_table = trainer.table_so_far()  # type: ignore[attr-defined]
        _write_partial(store, err)
        raise

    def figure(path: Path) -> None:
        from torchrl_cmdp.analysis.figures import cartpole_figure

        cartpole_figure([table], path)

    state = {
        "policy": trainer.policy.state_dict(),
        "multiplier": trainer.multiplier.state_dict(),
        "seeds": trainer.seeds,
    }
    _finish(store, cfg, table, state, trainer.diverged, len(trainer.seeds), figure)
    return table
