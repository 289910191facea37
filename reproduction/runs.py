"""The life cycle of a recipe's run: the Hydra job wrapper, thread setting, the run directory (skip, claim, finish),
partial results and the recipes' YAML defaults (docs/conventions.md §run directories)."""

from __future__ import annotations

import hashlib
import logging
import math
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

from reproduction.launchers import JOB_ERROR, exit_with_sweep, record_job_failure
from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.io.checkpoint import CheckpointError, Checkpoints, DiskFullError
from torchrl_cmdp.io.policy import save_policy
from torchrl_cmdp.io.store import RunDirectoryConflict, RunStore, comparable_config, fingerprint
from torchrl_cmdp.io.tables import Table
from torchrl_cmdp.utils import TrainingDivergedError, check_count

log = logging.getLogger(__name__)


def _digest(text: object) -> str:
    """``${digest:…}`` in a recipe's config: 16 hex digits of SHA-256, e.g. a search trial's directory named by its
    overrides (the full names exceed the file-name limit)."""
    return hashlib.sha256(str(text).encode()).hexdigest()[:16]


def register_resolvers() -> None:
    """The OmegaConf resolvers the recipes' configs use (``digest``); registered once, on import."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("digest"):
        OmegaConf.register_new_resolver("digest", _digest)


register_resolvers()


class ConfigError(ValueError):
    """A configuration value is out of range or unknown; raised before any work starts."""


def run_job(name: str, experiment: Callable[[Mapping[str, Any], Path], Any], cfg: Any) -> Any:
    """The body of a Hydra recipe: set the threads and run ``experiment`` in the job's directory.

    A single run turns a :class:`ConfigError` into a one-line message and a non-zero exit. Inside a multirun
    every failure stays the job's own (docs/conventions.md §sweeps): it is logged, recorded in the job's
    ``job_error.txt`` and the sweep goes on; :class:`~reproduction.launchers.SweepSummary` names the failed jobs
    at the end and makes the sweep exit non-zero. A launcher's worker process also stops when the process that
    launched the sweep dies (:func:`~reproduction.launchers.exit_with_sweep`).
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
    except (ConfigError, RunDirectoryConflict, CheckpointError) as err:
        if not multirun:
            sys.exit(f"{name}: invalid configuration: {err}")
        log.error("invalid configuration: %s", err)
        record_job_failure(output_dir, f"invalid configuration: {err}")
    except (TrainingDivergedError, DiskFullError) as err:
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


def preflight(name: str, argv: list[str] | None = None) -> None:
    """Before Hydra starts (and writes ``.hydra/`` and its log into the run directory): a single run given an
    existing ``hydra.run.dir`` is refused in one line, the directory untouched, when another process holds it or it
    holds a run of another fingerprint (the job checks both again when it claims the directory;
    docs/conventions.md §run directories)."""
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-m", "--multirun") or a.startswith("--") for a in argv):
        return
    dirs = [a.split("=", 1)[1] for a in argv if a.startswith("hydra.run.dir=")]
    if not dirs or not Path(dirs[-1]).is_dir():
        return
    store = RunStore(dirs[-1])
    try:
        store.check_free()
        cfg = composed_config(name, [a for a in argv if not a.startswith(("hydra.", "hydra/", "+hydra"))])
        if cfg is not None:
            store.check(cfg)
    except RunDirectoryConflict as err:
        sys.exit(f"{name}: invalid configuration: {err}")


#: a recipe whose primary config lives in another recipe's config directory (sharing its env configs)
CONFIG_DIRS = {"off_policy": "safe_control"}


def composed_config(name: str, overrides: list[str]) -> dict[str, Any] | None:
    """The recipe's resolved job configuration for ``overrides`` as its job will see it, e.g. to compute the
    fingerprint a run would have (``None``: it cannot be composed outside Hydra's run, e.g. an interpolation of
    Hydra's own config; the job decides then)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    config_dir = Path(__file__).resolve().parents[1] / "recipes" / "config" / CONFIG_DIRS.get(name, name)
    try:
        with initialize_config_dir(str(config_dir), version_base=None):
            return OmegaConf.to_container(compose(name, overrides=overrides), resolve=True)
    except Exception:  # noqa: BLE001 - any failure here is the job's to report, with Hydra's own message
        return None
    finally:
        GlobalHydra.instance().clear()


def set_threads(threads: object) -> None:
    """Set torch's intra-op thread count deliberately (oversubscription costs up to 20×; docs/conventions.md
    §threads), with a warning when ``threads > 1`` and the machine is already busy (:func:`busy_cores_warning`)."""
    try:
        n = check_count(threads, "threads")
    except ValueError as err:
        raise ConfigError(str(err)) from err
    message = busy_cores_warning(n, os.getloadavg()[0], os.cpu_count() or 1)
    if message:
        log.warning(message)
    torch.set_num_threads(n)


def busy_cores_warning(threads: int, load_average: float, cores: int) -> str | None:
    """The warning for ``threads > 1`` when the 1-minute load average exceeds the cores left free by this run's
    threads (``cores − threads``) by more than half a core: torch's threads then wait for each other on a shared
    core (5× measured)."""
    free = cores - threads
    if threads > 1 and load_average > free + 0.5:
        return (
            f"threads={threads} on a busy machine (load average {load_average:.1f}, {cores} cores): torch's threads "
            "will wait on each other, up to 5x slower (docs/conventions.md §threads); use threads=1."
        )
    return None


def already_complete(cfg: Mapping[str, Any], store: RunStore) -> bool:
    if cfg["resume"] and store.is_complete(cfg):
        log.info("%s is complete for this configuration: skipped (resume=false reruns it)", store.directory)
        return True
    return False


def start_run(cfg: Mapping[str, Any], store: RunStore) -> Checkpoints:
    """Claim the run directory; return its checkpoints (``checkpoint.pt`` every ``checkpoint_every`` iterations, to
    resume from with ``resume=true``; a fresh start deletes it)."""
    store.claim(cfg)
    every = check_count(cfg["checkpoint_every"], "checkpoint_every", minimum=0)
    path = store.directory / "checkpoint.pt"
    if not cfg["resume"]:
        Checkpoints(path, 0).delete()
    elif path.is_file():
        log.info("resuming from %s", path)
    return Checkpoints(path if every else None, every, fingerprint(cfg))


def finish_run(
    store: RunStore,
    cfg: Mapping[str, Any],
    table: Table,
    policy: Mapping[str, Any],
    diverged: list[dict[str, Any]],
    entries: int,
    figure: Callable[[Path], None],
) -> None:
    """Write the policies (``policy.pt``: ``policy`` holds the policy file's ``kind``, ``seeds`` and ``state``;
    docs/conventions.md §policy files), the metrics and the completion marker, then the figure (so a failing figure
    never costs the metrics), and release the directory; a diverged entry is a warning, every entry diverged an
    error."""
    try:
        config = {k: v for k, v in comparable_config(cfg).items() if k != "seeds"}
        save_policy(
            store.directory / "policy.pt", config=config, iteration=cfg["iterations"], fingerprint=fingerprint(cfg),
            **policy,
        )  # fmt: skip
        log.info("wrote %s", store.write(table, cfg, diverged=diverged))
        Checkpoints(store.directory / "checkpoint.pt", 0).delete()
    finally:
        store.unlock()
    for entry in diverged:
        log.warning(
            "diverged (rows end before it): %s seed %s at iteration %s",
            entry["config"],
            entry["seed"],
            entry["iteration"],
        )
    if cfg["figure"]:
        figure(store.directory / "figure.png")
    if len(diverged) == entries:
        raise TrainingDivergedError(f"every run diverged; the iterations before it are in {store.metrics_path}.")


def write_partial(store: RunStore, table: Table | None) -> None:
    """Write the rows computed before a failure to ``metrics.partial.csv``, and release the directory."""
    store.unlock()
    if table is not None and len(table):
        log.error(
            "run failed; the iterations computed before it are in %s",
            table.write_csv(store.directory / "metrics.partial.csv"),
        )


def recipe_defaults(path: str | Path) -> dict[str, Any]:
    """The top-level values of a recipe's YAML (``recipes/config/<name>/<name>.yaml``) without its ``defaults``
    list and ``hydra`` section: what a configuration built outside Hydra (the report's runs) starts from."""
    from omegaconf import OmegaConf

    values = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    return {k: v for k, v in values.items() if k not in ("defaults", "hydra")}


def gridworld_dual_settings() -> dict[str, Any]:
    """The gridworld recipe's dual settings from its YAML (the one source): ``multiplier_timing``,
    ``max_multiplier``, ``initial_multiplier`` — what ``run_tabular_sweep(..., **gridworld_dual_settings())`` needs
    beside the seeds, iterations and estimator (the benchmarks' and tests' sweeps)."""
    values = recipe_defaults(
        Path(__file__).resolve().parents[1] / "recipes" / "config" / "gridworld" / "gridworld.yaml"
    )
    return {k: values[k] for k in ("multiplier_timing", "max_multiplier", "initial_multiplier")}


def search_score(rows: list[dict], constraints: ConstraintSet, tail: int) -> float:
    """What a search maximises (docs/neural.md §search): over the seeds' rows of the last ``tail`` iterations,
    ``mean episode return − 10 · Σ_k max(0, v_k)`` with ``v_k`` the constraint violation of the mean episode
    cost (``J − d`` for a cost, ``b − J`` for a utility): each unit over a budget costs ten of return. Rows
    without a finished episode (NaN) are left out; a run with none scores ``−inf``."""
    last = max(int(r["iteration"]) for r in rows)
    recent = [
        [float(r["episode_return"]), *(float(r[f"episode_cost_{k}"]) for k in range(len(constraints)))]
        for r in rows
        if int(r["iteration"]) > last - tail
    ]
    finite = torch.tensor(recent, dtype=torch.float64)
    finite = finite[finite.isfinite().all(-1)]
    if not len(finite):
        return -math.inf
    overshoot = constraints.violation(finite[:, 1:].mean(0)).clamp_min(0).sum()
    return float(finite[:, 0].mean() - 10.0 * overshoot)
