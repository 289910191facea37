"""Batched experiments: a grid of hyperparameters × seeds as one tensor program per structural group.

Every configuration of the grid is run for every seed. Configurations that share their *structural*
hyperparameters (sMDPO's ``m``, flags) form one batch of ``n_configs × n_seeds`` independent problems; the
batchable hyperparameters (step sizes, η, COCOB's α) become ``[B]`` tensors. A single run is the grid with
one configuration.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_cmdp.algorithms import (
    build_tabular_algorithm,
    check_hyperparameters,
    flatten_sections,
    get_algorithm,
    nest_sections,
)
from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.estimators.config import EstimatorConfig
from torchrl_cmdp.exact.lp import dual_bound, solve_cmdp
from torchrl_cmdp.io.checkpoint import Checkpoints
from torchrl_cmdp.io.tables import Table
from torchrl_cmdp.trainers.primal_dual import TabularPrimalDualTrainer, iterate
from torchrl_cmdp.utils import check_count, check_seeds

#: a group's loop: ``(trainer, start, iterations, save, description)``, as :func:`~torchrl_cmdp.trainers.primal_dual.
#: iterate` (``recipes/gridworld.py`` passes its own, written out)
Loop = Callable[[TabularPrimalDualTrainer, int, int, Callable[[int], None], str], None]


@dataclass
class SweepResult:
    """A tidy metrics table plus the final policies and multipliers of every (configuration, seed)."""

    table: Table
    configs: list[dict[str, Any]]
    seeds: list[int]
    final_probs: torch.Tensor  # [n_configs, n_seeds, S, A]
    final_multipliers: torch.Tensor  # [n_configs, n_seeds, K]
    #: the (configuration, seed) entries that diverged: ``{"config", "seed", "iteration"}`` each
    diverged: list[dict[str, Any]] = field(default_factory=list)

    def state_dict(self) -> dict[str, Any]:
        return {
            "configs": self.configs,
            "seeds": self.seeds,
            "probs": self.final_probs,
            "multipliers": self.final_multipliers,
        }


def expand_grid(hyperparameters: Mapping[str, Any], grid: Mapping[str, Any] | None) -> list[dict]:
    """All configurations: the fixed ``hyperparameters`` with every combination of ``grid`` values, both by dotted
    names (``{"dual.lr": [0.1, 1]}`` and ``{"dual": {"lr": [0.1, 1]}}`` are one axis)."""
    hyperparameters, grid = flatten_sections(hyperparameters), flatten_sections(grid or {})
    unknown = set(grid) - set(hyperparameters)
    if unknown:
        raise ValueError(f"unknown grid axis {sorted(unknown)}; accepted: {sorted(hyperparameters)}.")
    for key, values in grid.items():
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or len(values) == 0:
            raise ValueError(f"grid.{key} must be a non-empty list of values, got {values!r}.")
    keys = list(grid)
    return [{**hyperparameters, **dict(zip(keys, combo, strict=True))} for combo in itertools.product(*grid.values())]


def run_tabular_sweep(
    model: TabularCMDP,
    algorithm: str,
    *,
    seeds: Sequence[int],
    iterations: int,
    estimator: EstimatorConfig,
    multiplier_timing: str,
    max_multiplier: float | torch.Tensor | None,
    initial_multiplier: float,
    hyperparameters: Mapping[str, Any] | None = None,
    grid: Mapping[str, Sequence[Any]] | None = None,
    log_every: int = 1,
    progress: bool = True,
    checkpoints: Checkpoints | None = None,
    loop: Loop = iterate,
) -> SweepResult:
    """Run ``algorithm`` on ``model`` for every configuration of ``grid`` and every seed, batched: the
    configurations that differ only in batchable values share one trainer (:func:`_build_groups`), each group run
    (or loaded, when a checkpoint holds it finished) by :func:`_run_group`.

    Args:
        model: the CMDP.
        algorithm: ``"smdpo"``, ``"gda"`` or ``"cbp"``.
        seeds: run numbers (they fix the initial policies; docs/reference.md §5).
        iterations: ``T``; the log holds ``π_0 … π_T``.
        hyperparameters: fixed overrides of the algorithm's defaults (the paper's Table 1 with the exact
            estimator, Table 2 with TD), nested (``{"dual": {"lr": 0.1}}``) or by dotted name (``{"dual.lr": 0.1}``).
        grid: hyperparameter → list of values to sweep (the cartesian product is run); a nested section's entry
            by its dotted name (``"dual.lr"``) or nested (``{"dual": {"lr": [...]}}``).
        estimator: how ``Q`` and ``J`` are obtained (``EstimatorConfig("exact")`` for model-based runs).
        multiplier_timing: ``"current"`` (λ_t, the reference code) or ``"next"`` (λ_{t+1}).
        max_multiplier: ``λ_max``; ``None`` uses ``2U`` (docs/reference.md §2).
        log_every: keep every ``log_every``-th iteration in the table (the last one always).
        initial_multiplier: ``λ₀`` (the reference code: 1).
        checkpoints: where and how often the whole state is saved (and after each structural group); a run
            started with its checkpoint present continues from it and gives the same numbers as one uninterrupted
            run (docs/conventions.md §resume). ``None``: no checkpoints.
        loop: each group's iterations (:data:`Loop`; ``recipes/gridworld.py`` passes its own).

    Every configuration is validated (and the LP solved) before any iteration runs. A diverging
    (configuration, seed) entry ends its rows at its last finite iteration and is listed in ``diverged``; the
    others run to the end.
    """
    seeds = check_seeds(seeds)
    iterations = check_count(iterations, "iterations")
    log_every = check_count(log_every, "log_every")
    setting = "model_based" if estimator.is_exact else "model_free"
    hp = check_hyperparameters(algorithm, nest_sections(flatten_sections(hyperparameters or {})), setting)
    configs = expand_grid(hp, grid)
    solution = solve_cmdp(model)
    lam_max = 2.0 * dual_bound(model) if max_multiplier is None else max_multiplier

    trainers = _build_groups(model, algorithm, configs, seeds, estimator, solution.value, lam_max,
                             initial_multiplier=initial_multiplier, multiplier_timing=multiplier_timing,
                             progress=progress)  # fmt: skip
    checkpoints = checkpoints or Checkpoints(None, 0)
    return _run_groups(
        model, algorithm, trainers, configs, seeds, iterations, estimator, grid, log_every, checkpoints, loop
    )


def _run_groups(
    model: TabularCMDP,
    algorithm: str,
    trainers: list[tuple[list[int], TabularPrimalDualTrainer]],
    configs: list[dict[str, Any]],
    seeds: list[int],
    iterations: int,
    estimator: EstimatorConfig,
    grid: Mapping[str, Sequence[Any]] | None,
    log_every: int,
    checkpoints: Checkpoints,
    loop: Loop,
) -> SweepResult:
    """Every group run in turn (:func:`_run_group`, its finished state checkpointed), its tidy table, diverged
    entries and final policies and multipliers gathered in the configurations' order; a failure carries the
    tables so far (``partial_table``)."""
    n_seeds = len(seeds)
    final_probs = torch.zeros(len(configs), n_seeds, model.n_states, model.n_actions, dtype=torch.float64)
    final_lam = torch.zeros(len(configs), n_seeds, model.n_constraints, dtype=torch.float64)
    tables: list[Table] = []
    diverged: list[dict[str, Any]] = []
    identity = repr((algorithm, configs, seeds, iterations))
    saved = checkpoints.load(identity) or {"done": {}, "current": None}
    for g, (members, trainer) in enumerate(trainers):
        group_configs = [configs[i] for i in members]
        try:
            log = _run_group(trainer, g, len(trainers), algorithm, iterations, saved, checkpoints, identity, loop)
        except BaseException as err:  # keep what was computed: the caller writes it as partial metrics
            partial = _tidy(trainer.log(), algorithm, model, group_configs, seeds, 1, estimator, None)
            err.partial_table = Table.concat([*tables, partial])  # type: ignore[attr-defined]
            raise
        tables.append(_tidy(log, algorithm, model, group_configs, seeds, log_every, estimator, trainer.diverged_at))
        diverged += _diverged_entries(trainer.diverged_at, group_configs, seeds, flatten_sections(grid or {}))
        idx = torch.tensor(members)
        final_probs[idx] = trainer.policy.probs().reshape(len(members), n_seeds, model.n_states, model.n_actions)
        final_lam[idx] = trainer.multiplier.value.reshape(len(members), n_seeds, -1)
    return SweepResult(Table.concat(tables), configs, seeds, final_probs, final_lam, diverged)


def _diverged_entries(
    diverged_at: torch.Tensor, configs: list[dict[str, Any]], seeds: list[int], axes: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """``{"config", "seed", "iteration"}`` of each diverged entry of a group's batch ``[configs × seeds]`` (the
    config by its grid axes, or whole without a grid)."""
    out = []
    for entry in torch.nonzero(diverged_at >= 0).flatten().tolist():
        config = configs[entry // len(seeds)]
        named = {k: config[k] for k in axes} or config
        out.append({"config": named, "seed": seeds[entry % len(seeds)], "iteration": int(diverged_at[entry])})
    return out


def _build_groups(
    model: TabularCMDP,
    algorithm: str,
    configs: list[dict[str, Any]],
    seeds: list[int],
    estimator: EstimatorConfig,
    optimal_value: torch.Tensor,
    lam_max: float | torch.Tensor,
    **trainer_options: Any,
) -> list[tuple[list[int], TabularPrimalDualTrainer]]:
    """One trainer per structural group of ``configs`` (the configurations that differ only in batchable values),
    its batch ``[configs of the group × seeds]``; every one is built, and so validated, before any runs."""
    spec = get_algorithm(algorithm)
    initial_multiplier = trainer_options.pop("initial_multiplier")
    groups: dict[tuple, list[int]] = {}
    for i, config in enumerate(configs):
        groups.setdefault(tuple(repr(config[k]) for k in spec.structural), []).append(i)
    trainers = []
    for members in groups.values():
        group_configs = [configs[i] for i in members]
        batch_seeds = seeds * len(members)
        batched = {
            k: torch.tensor([float(c[k]) for c in group_configs for _ in seeds], dtype=torch.float64)
            for k in spec.batchable
        }
        # every entry reaches the builder (one it does not take is an error there): the group's shared values, the
        # batchable ones as [B] tensors
        parts = build_tabular_algorithm(
            algorithm, model, batch_seeds, lam_max, initial_multiplier, **nest_sections({**group_configs[0], **batched})
        )
        trainer = TabularPrimalDualTrainer(
            model,
            parts.policy,
            parts.policy_update,
            parts.multiplier,
            estimator.build(model, batch_seeds, parts.policy, occupancy=parts.state_weighting == "occupancy"),
            optimal_value,
            state_weighting=parts.state_weighting,
            **trainer_options,
        )
        trainers.append((members, trainer))
    return trainers


def _run_group(
    trainer: TabularPrimalDualTrainer,
    g: int,
    n_groups: int,
    algorithm: str,
    iterations: int,
    saved: dict[str, Any],
    checkpoints: Checkpoints,
    identity: str,
    loop: Loop,
) -> TensorDict:
    """Group ``g``'s log: loaded where the checkpoint ``saved`` holds it finished, else run by ``loop`` (from the
    checkpoint's state of it, if any) and then recorded as finished in ``saved``."""
    if g in saved["done"]:
        trainer.load_state_dict(saved["done"][g]["modules"])
        return saved["done"][g]["log"]

    def save(t: int) -> None:  # the state to continue at iteration t, when a checkpoint is due
        if checkpoints.due(t):
            saved["current"] = {"group": g, "state": trainer.snapshot(t)}
            checkpoints.save(saved, identity)

    resume = saved["current"]["state"] if saved["current"] and saved["current"]["group"] == g else None
    desc = f"{algorithm} [{g + 1}/{n_groups}]" if n_groups > 1 else algorithm
    loop(trainer, trainer.resume(resume), iterations, save, desc)
    log = trainer.log()
    if checkpoints.enabled:
        saved["done"][g] = {"modules": trainer.state_dict(), "log": log}
        saved["current"] = None
        checkpoints.save(saved, identity)
    return log


def _tidy(
    log: TensorDict,
    algorithm: str,
    model: TabularCMDP,
    configs: list[dict],
    seeds: list[int],
    log_every: int,
    estimator: EstimatorConfig,
    diverged_at: torch.Tensor | None,
) -> Table:
    """``log[T+1, B]`` → one row per (configuration, seed, kept iteration); a diverged entry's rows end before
    the iteration it diverged at."""
    n_iter = log.shape[0]
    if n_iter == 0:
        return Table({})
    keep = np.unique(np.r_[np.arange(0, n_iter, log_every), n_iter - 1])
    B = len(configs) * len(seeds)
    iteration = np.tile(keep, B)
    entry = np.repeat(np.arange(B), len(keep))
    if diverged_at is None:
        rows = np.ones(len(entry), dtype=bool)
    else:
        end = np.where(diverged_at.numpy() >= 0, diverged_at.numpy(), n_iter)
        rows = iteration < end[entry]
    iteration, entry = iteration[rows], entry[rows]
    config_index, seed_index = entry // len(seeds), entry % len(seeds)

    def column(x: torch.Tensor) -> np.ndarray:  # [T+1, B] → rows
        return x[keep].transpose(0, 1).reshape(-1).numpy()[rows]

    columns: dict[str, np.ndarray] = {
        "algorithm": np.full(len(entry), algorithm, dtype=object),
        "estimator": np.full(len(entry), estimator.name, dtype=object),
        "gamma": np.full(len(entry), model.gamma),
        "seed": np.asarray(seeds)[seed_index],
        "iteration": iteration,
    }
    if not estimator.is_exact:
        columns["n_samples"] = np.full(len(entry), estimator.n_samples)
    for key in configs[0]:
        columns[key] = np.asarray([configs[i][key] for i in config_index], dtype=object)
    columns["og"] = column(log["optimality_gap"])
    columns["j_r"] = column(log["j_reward"])
    K = model.n_constraints
    per_constraint = {"cv": "violation", "lam": "multiplier", "j_c": "j_cost"}
    if not estimator.is_exact:
        columns["j_r_hat"] = column(log["j_reward_hat"])
        per_constraint["j_c_hat"] = "j_cost_hat"
    for name, key in per_constraint.items():
        for k in range(K):
            columns[name if K == 1 else f"{name}_{k}"] = column(log[key][..., k])
    return Table(columns)
