"""The frame both neural recipes share (``recipes/safe_control.py``, ``recipes/off_policy.py``): the claimed run
directory around ``build`` and ``train``, and what each iteration leaves in it (docs/conventions.md §run
directories)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from reproduction.runs import search_score
from torchrl_cmdp.deploy.evaluation import TrainingEvaluation
from torchrl_cmdp.deploy.policy import PolicySaver
from torchrl_cmdp.envs.gym import raw_seconds_per_million
from torchrl_cmdp.io.checkpoint import Checkpoints, MetricsCSV
from torchrl_cmdp.io.loggers import MetricsLogger
from torchrl_cmdp.io.store import RunStore, fingerprint
from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDual
from torchrl_cmdp.utils import TrainingDivergedError

log = logging.getLogger(__name__)


def run_in(cfg: DictConfig, run_dir: Path, build: Callable, train: Callable) -> float:
    """``build(cfg) → (run, plan)`` and ``train(run, plan, …)`` in the claimed run directory (the neural recipes'
    shared frame: this one's and ``recipes/off_policy.py``'s); the score."""
    store = RunStore(run_dir)
    store.lock()
    try:  # the directory is this process's until the run ends, however it ends
        store.check(cfg)  # a directory of another fingerprint: refused before any work
        if cfg.resume and store.is_complete(cfg):
            log.info("%s is complete for this configuration: skipped (resume=false reruns it)", run_dir)
            return float(store.marker()["score"])
        run, plan = build(cfg)
        store.claim(cfg)
        return train_in(store, run, plan, cfg, train)
    finally:
        store.unlock()


def train_in(store: RunStore, run: OnPolicyPrimalDual, plan: Any, cfg: DictConfig, train: Callable) -> float:
    """The claimed run (its settings checked): its writers, the loop, the final policy and the marker."""
    run_dir, iterations, eval_every = store.directory, int(cfg.iterations), int(cfg.eval_every)

    # one row per seed and iteration in metrics.csv (and TorchRL's logger beside it), a checkpoint every k iterations
    name, env_name = cfg.algorithm.name, cfg.env.name
    columns = [{"algorithm": name, "env": env_name, "seed": s} for s in run.seeds]
    metrics = MetricsCSV(run_dir / "metrics.csv", {}, columns)
    logger = MetricsLogger(cfg.logger, run_dir, f"{env_name}_{name}", id_columns=("seed",))
    checkpoints = Checkpoints(run_dir / "checkpoint.pt", int(cfg.checkpoint_every), fingerprint(cfg))
    if not cfg.resume:
        checkpoints.delete()
        for stale in ("eval.csv", "best_policy.pt", "complete.json"):
            (run_dir / stale).unlink(missing_ok=True)
    saver = PolicySaver(
        run, OmegaConf.to_container(cfg.network), OmegaConf.to_container(cfg.env), fingerprint(cfg), run_dir
    )
    evaluation = None
    if eval_every:  # the seeds' evaluation episodes on an env of their own: [seeds, eval_episodes]
        evaluation = TrainingEvaluation.of_task(
            OmegaConf.to_container(cfg.env), run.multiplier.constraints, run.seeds, run.env.batch_dims == 2,
            every=eval_every, episodes=int(cfg.eval_episodes), iterations=iterations, run_dir=run_dir,
        )  # fmt: skip
    try:
        train(run, plan, iterations, RunRecords(metrics, checkpoints, logger, evaluation, saver), cfg.progress)
    except TrainingDivergedError as error:
        message = f"{error} The {len(metrics.rows)} rows so far are in {metrics.path}."
        raise TrainingDivergedError(message) from error
    finally:
        run.shutdown()
        if evaluation is not None:
            evaluation.env.close()
        logger.flush()
    saver.save(iterations)
    diverged = run.diverged_seeds()
    for entry in diverged:
        log.warning("seed %s diverged at iteration %s: its rows end before it", entry["seed"], entry["iteration"])
    value = search_score(metrics.rows, run.multiplier.constraints, int(cfg.score_tail))
    store.complete(cfg, iterations=iterations, diverged=diverged, score=value)
    checkpoints.delete()
    log.info("score %.3f (mean return of the last %d iterations minus 10 x the overshoot)", value, cfg.score_tail)
    if cfg.figure:
        from reproduction.figures import learning_curves

        learning_curves(metrics.path, run_dir / "figure.png", budgets=list(cfg.env.budgets))
    return value


class RunRecords:
    """What each iteration of a neural run leaves in its directory (both neural recipes'): the evaluation episodes
    of ``π_{t+1}`` every ``eval_every`` iterations, apart from training (docs/conventions.md §evaluation); the row
    with its times — ``seconds`` and ``cpu_seconds`` of training, ``eval_seconds``, and ``raw_seconds_per_1e6``, the
    simulator's own speed measured in this process, comparable across days (docs/neural.md §speed); TorchRL's
    logger; the checkpoint with ``policy.pt`` every ``checkpoint_every`` iterations."""

    def __init__(
        self,
        metrics: MetricsCSV,
        checkpoints: Checkpoints,
        logger: MetricsLogger | None = None,
        evaluation: TrainingEvaluation | None = None,
        saver: PolicySaver | None = None,
    ) -> None:
        self.metrics, self.checkpoints, self.logger = metrics, checkpoints, logger
        self.evaluation, self.saver = evaluation, saver
        self.extras = {} if evaluation is None else {"evaluation": evaluation}
        self.raw: float | None = None

    def resume(self, run: OnPolicyPrimalDual) -> int:
        """The checkpoint into the run, its rows and evaluations (if there is one); the iteration to start at."""
        self.raw = raw_seconds_per_million(run.env) if run.collector_kind == "single" else None
        return self.checkpoints.resume(run, self.metrics, self.extras)

    def end_iteration(
        self, t: int, run: OnPolicyPrimalDual, estimates: TensorDictBase, lam: torch.Tensor,
        diagnostics: dict[str, Any], tic: float, cpu: float,
    ) -> None:  # fmt: skip
        """Iteration ``t``'s records, its training timed from ``tic`` (wall) and ``cpu`` (process time)."""
        seconds, cpu_seconds = time.perf_counter() - tic, time.process_time() - cpu
        tic = time.perf_counter()
        if self.evaluation is not None and self.evaluation.due(t + 1):
            self.evaluation(t + 1, self.saver.record())
        row = run.metrics(estimates, lam, seconds, diagnostics)
        times = {"cpu_seconds": cpu_seconds, "eval_seconds": time.perf_counter() - tic, "raw_seconds_per_1e6": self.raw}
        for key, value in ((k, v) for k, v in times.items() if v is not None):
            row.set(key, torch.full(run.problem_shape, value, dtype=torch.float64))
        rows = self.metrics.append(t, row, keep=run.alive)
        if self.logger is not None:
            self.logger.log(rows)
        if self.checkpoints.after(t + 1, run, self.metrics, self.extras) and self.saver is not None:
            self.saver.save(t + 1)
        if not run.alive.any():
            raise TrainingDivergedError(f"every seed diverged (a non-finite loss or parameter) by iteration {t}.")
