"""Evaluation episodes of a trained policy, and the best feasible policy of a run (docs/conventions.md §evaluation).

An evaluation runs one episode in each of ``E`` envs per seed, the seeds' policies stacked on an env of batch
``[seeds, E]``, under TorchRL's exploration type (``deterministic``: the mean action; ``random``: a sample from
each seed's own evaluation stream). The envs' start states come from the **evaluation stream** of each seed,
``(seed, −1)`` (:func:`evaluation_seed`), an index the training iterations ``t ≥ 0`` never use, so evaluation draws
nothing from training's streams and the same run directory gives the same numbers every time; every evaluation of
a run (during training and after it) starts from the same states, so two evaluations differ by the policy only.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.deploy.env import make_task_env
from torchrl_cmdp.deploy.policy import build_policy
from torchrl_cmdp.io.checkpoint import MetricsCSV
from torchrl_cmdp.io.files import atomic_write
from torchrl_cmdp.io.policy import save_policy
from torchrl_cmdp.modules.sampling import PerProblemSampler

Exploration = Literal["deterministic", "random"]
EXPLORATIONS: dict[str, ExplorationType] = {
    "deterministic": ExplorationType.DETERMINISTIC,
    "random": ExplorationType.RANDOM,
}


def evaluation_seed(seed: int) -> int:
    """The start of seed ``seed``'s evaluation stream: ``(seed, −1)``, where training seeds iteration ``t`` from
    ``(seed, t)``, ``t ≥ 0`` (:meth:`~torchrl_cmdp.trainers.on_policy.OnPolicyPrimalDual.seed_iteration`)."""
    return hash((int(seed), -1)) % (2**31 - 1)


def check_exploration(exploration: str) -> ExplorationType:
    if exploration not in EXPLORATIONS:
        raise ValueError(f"exploration must be one of {sorted(EXPLORATIONS)}, got {exploration!r}.")
    return EXPLORATIONS[exploration]


def seed_evaluation(env: EnvBase, policy: TensorDictSequential, seeds: Sequence[int]) -> None:
    """Seed the env's start states and the policy's action streams (a :class:`PerProblemSampler`) from the
    evaluation streams of ``seeds``."""
    streams = [evaluation_seed(s) for s in seeds]
    base = getattr(env, "base_env", env)
    if hasattr(base, "seed_problems"):
        base.seed_problems(streams)
    else:  # a user's env: one stream for its batch
        env.set_seed(streams[0])
    for module in policy.modules():
        if isinstance(module, PerProblemSampler):
            module.seed_problems(streams)


@torch.no_grad()
def run_episodes(
    policy: TensorDictSequential,
    env: EnvBase,
    *,
    exploration: Exploration = "deterministic",
    max_steps: int = 100_000,
) -> TensorDict:
    """The first episode of every env of ``env`` under ``policy``: a TensorDict of the env's batch with
    ``episode_return``, ``episode_cost [K]`` (undiscounted sums) and ``episode_length``. Envs that finish early are
    reset by TorchRL (``step_and_maybe_reset``) and their later steps are not counted; the loop ends when every env
    has finished one episode (or after ``max_steps``)."""
    exploration_type = check_exploration(exploration)
    shape = env.batch_size
    total = torch.zeros(shape, dtype=torch.float64)
    costs: torch.Tensor | None = None
    length = torch.zeros(shape, dtype=torch.long)
    finished = torch.zeros(shape, dtype=torch.bool)
    with set_exploration_type(exploration_type):
        td = env.reset()
        for _ in range(max_steps):
            td = policy(td)
            td, root = env.step_and_maybe_reset(td)
            step = td.get("next")
            live = ~finished
            cost = step.get("cost").to(torch.float64)
            costs = torch.zeros_like(cost) if costs is None else costs
            total += step.get("reward").reshape(shape).to(torch.float64) * live
            costs += cost * live.unsqueeze(-1)
            length += live.long()
            finished |= step.get("done").reshape(shape)
            if finished.all():
                break
            td = root
    return TensorDict(episode_return=total, episode_cost=costs, episode_length=length, batch_size=shape)


def evaluation_policy(
    record: Mapping[str, Any], seeds: Sequence[int], exploration: Exploration
) -> TensorDictSequential:
    """The stacked policy of ``seeds`` of ``record``; ``random``: each seed samples from its own stream."""
    policy = build_policy(record, list(seeds))
    if exploration == "random":
        n_problems = len(seeds) if record["config"]["batched"] else None
        policy = TensorDictSequential(*policy[:-1], PerProblemSampler(policy[-1], n_problems))
    return policy


def evaluate_record(
    record: Mapping[str, Any],
    env: EnvBase,
    *,
    seeds: Sequence[int] | None = None,
    exploration: Exploration = "deterministic",
) -> TensorDict:
    """Evaluation episodes of a neural policy record's ``seeds`` (``None``: all) on ``env`` (batch ``[seeds, E]``, or
    ``[E]`` for a run whose env had no seed dim), every seed at once, from the evaluation streams: ``[seeds, E]``
    episode statistics (:func:`run_episodes`)."""
    check_exploration(exploration)
    seeds = list(record["seeds"] if seeds is None else seeds)
    policy = evaluation_policy(record, seeds, exploration)
    seed_evaluation(env, policy, seeds)
    episodes = run_episodes(policy, env, exploration=exploration)
    return episodes if episodes.batch_dims == 2 else episodes.unsqueeze(0)


def summary(episodes: TensorDictBase, constraints: ConstraintSet) -> TensorDict:
    """Per seed (the leading dim of ``episodes [seeds, E]``): the mean return and costs, their standard errors and
    the share of episodes within each budget (``violation ≤ 0``)."""
    E = episodes.shape[-1]
    ret, cost = episodes.get("episode_return"), episodes.get("episode_cost")

    def se(x: torch.Tensor) -> torch.Tensor:
        return x.std(1, correction=1) / math.sqrt(E) if E > 1 else torch.full_like(x.mean(1), math.nan)

    return TensorDict(
        eval_return=ret.mean(1),
        eval_return_se=se(ret),
        eval_cost=cost.mean(1),
        eval_cost_se=se(cost),
        eval_within_budget=(constraints.violation(cost) <= 0).to(torch.float64).mean(1),
        batch_size=episodes.shape[:1],
    )


def eval_rows(
    path: str | os.PathLike | None, seeds: Sequence[int], episodes: int, policy: str, exploration: str
) -> MetricsCSV:
    """The ``eval.csv`` writer of a ``[seeds, episodes]`` evaluation: a row per seed and episode."""
    columns = [
        {"seed": int(s), "policy": policy, "exploration": exploration, "episode": e}
        for s in seeds
        for e in range(episodes)
    ]
    return MetricsCSV(path, {}, columns)


def merge_eval_csv(path: str | os.PathLike, rows: list[dict[str, Any]]) -> Path:
    """Write ``rows`` into ``path`` in place of its rows of the same (seed, policy, exploration), keeping the others
    (e.g. the evaluations made during training), atomically."""
    path = Path(path)
    replaced = {(str(r["seed"]), str(r["policy"]), str(r["exploration"])) for r in rows}
    kept = []
    if path.is_file():
        with open(path, newline="") as f:
            kept = [r for r in csv.DictReader(f) if (r["seed"], r["policy"], r["exploration"]) not in replaced]
    fields = list(dict.fromkeys([*(kept[0] if kept else {}), *rows[0]]))

    def write(f) -> None:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows([*kept, *rows])

    return atomic_write(path, write)


class BestFeasiblePolicy:
    """Each seed's best feasible evaluated policy, FSRL's rule (docs/conventions.md §evaluation): the highest mean
    evaluation return among the evaluations whose mean cost is within every budget; while a seed has none, the one
    with the least total violation ``Σ_k max(0, v_k)``. Written to ``best_policy.pt`` when a seed's best changes:
    a policy file whose seed ``p`` slice is seed ``p``'s best, with the iteration of each (a list).

    Args:
        path: the file (``None``: kept in memory).
        constraints: the run's declaration (budgets and senses).
        n_seeds: the number of seeds.
    """

    def __init__(self, path: str | os.PathLike | None, constraints: ConstraintSet, n_seeds: int) -> None:
        self.path = None if path is None else Path(path)
        self.constraints = constraints
        self.iteration = torch.full((n_seeds,), -1, dtype=torch.long)
        self.feasible = torch.zeros(n_seeds, dtype=torch.bool)
        self.eval_return = torch.full((n_seeds,), -math.inf, dtype=torch.float64)
        self.violation = torch.full((n_seeds,), math.inf, dtype=torch.float64)
        self.record: dict[str, Any] | None = None

    def better(self, means: TensorDictBase, violation: torch.Tensor) -> torch.Tensor:
        """``[seeds]``: where an evaluation's means (and total violation ``[seeds]``) beat the seed's best so far."""
        feasible = violation <= 0
        ret = means.get("eval_return")
        return (feasible & (~self.feasible | (ret > self.eval_return))) | (
            ~feasible & ~self.feasible & (violation < self.violation)
        )

    def update(self, iteration: int, means: TensorDictBase, record: Mapping[str, Any]) -> torch.Tensor:
        """Take the seeds where ``record`` (evaluated as ``means``) is better; returns them ``[seeds]``."""
        violation = self.constraints.violation(means.get("eval_cost")).clamp_min(0).sum(-1)
        better = self.better(means, violation)
        if not better.any():
            return better
        self.iteration = torch.where(better, iteration, self.iteration)
        self.feasible = torch.where(better, violation <= 0, self.feasible)
        self.eval_return = torch.where(better, means.get("eval_return"), self.eval_return)
        self.violation = torch.where(better, violation, self.violation)
        self.record = _take_seeds(self.record, record, better)
        if self.path is not None:
            self.save()
        return better

    def save(self) -> None:
        record = self.record
        assert record is not None
        config = {
            **record["config"],
            "selection": {
                "rule": "highest mean evaluation return within every budget, else the least total violation",
                "eval_return": self.eval_return.tolist(),
                "feasible": self.feasible.tolist(),
            },
        }
        save_policy(
            self.path,
            kind="neural",
            seeds=record["seeds"],
            state=record["state"],
            config=config,
            iteration=self.iteration.tolist(),
            fingerprint=record.get("fingerprint"),
        )

    def state_dict(self) -> dict[str, Any]:
        return {
            "iteration": self.iteration.clone(),
            "feasible": self.feasible.clone(),
            "eval_return": self.eval_return.clone(),
            "violation": self.violation.clone(),
            "record": self.record,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.iteration, self.feasible = state["iteration"].clone(), state["feasible"].clone()
        self.eval_return, self.violation = state["eval_return"].clone(), state["violation"].clone()
        self.record = state["record"]
        if self.path is not None and self.record is not None:
            self.save()  # the file as of the checkpoint: a later best written by a killed process is undone


def _take_seeds(old: Mapping[str, Any] | None, new: Mapping[str, Any], take: torch.Tensor) -> dict[str, Any]:
    """``new``'s stacked actor parameters and observation statistics where ``take [seeds]``, ``old``'s elsewhere; a
    best policy keeps no multiplier state (a dual rule's state, e.g. PID's history, is not one entry per seed)."""
    state = {k: v for k, v in new["state"].items() if k in ("actor", "observation_norm")}
    if old is None or not new["config"]["batched"]:
        return {**new, "state": _clone(state)}

    def mix(a: Any, b: Any) -> Any:
        if isinstance(b, torch.Tensor):
            return torch.where(take.reshape(-1, *([1] * (b.ndim - 1))), b, a)
        if isinstance(b, Mapping):
            return {k: mix(a[k], v) for k, v in b.items()}
        return b

    return {**new, "state": mix(old["state"], state)}


def _clone(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.clone()
    if isinstance(value, Mapping):
        return {k: _clone(v) for k, v in value.items()}
    return value


class TrainingEvaluation:
    """Evaluation during training (``eval_every``, ``eval_episodes``): every ``every`` iterations and after the last,
    the current policy's evaluation episodes on a separate env of batch ``[seeds, episodes]``, a row per seed and
    episode appended to ``eval.csv`` (``policy = "training"``, ``iteration`` = the iterations trained) and each seed's
    :class:`BestFeasiblePolicy` kept as ``best_policy.pt``. Its rows and best policies are in the run's checkpoint,
    so a resumed run's ``eval.csv`` equals an uninterrupted one's.
    """

    def __init__(
        self,
        env: EnvBase,
        constraints: ConstraintSet,
        seeds: Sequence[int],
        *,
        every: int,
        episodes: int,
        iterations: int,
        run_dir: str | os.PathLike | None,
        exploration: Exploration = "deterministic",
    ) -> None:
        check_exploration(exploration)
        self.env, self.constraints, self.seeds = env, constraints, [int(s) for s in seeds]
        self.every, self.episodes, self.iterations, self.exploration = every, episodes, iterations, exploration
        directory = None if run_dir is None else Path(run_dir)
        self.rows = eval_rows(
            None if directory is None else directory / "eval.csv", seeds, episodes, "training", exploration
        )
        self.best = BestFeasiblePolicy(
            None if directory is None else directory / "best_policy.pt", constraints, len(seeds)
        )

    @classmethod
    def of_task(
        cls,
        env_settings: Mapping[str, Any],
        constraints: ConstraintSet,
        seeds: Sequence[int],
        batched: bool,
        **options: Any,
    ) -> TrainingEvaluation:
        """The evaluation of a recipe's task: an env of its own from the run's ``env`` settings, ``[seeds,
        episodes]`` (``batched``; else ``[episodes]``) with raw observations (the policy carries the statistics);
        ``options`` as the constructor's (``every``, ``episodes``, ``iterations``, ``run_dir``)."""
        env = make_task_env(
            dict(env_settings),
            problems=len(seeds) if batched else None,
            envs_per_seed=options["episodes"],
            normalize_observations=False,
        )
        return cls(env, constraints, seeds, **options)

    def due(self, iterations_done: int) -> bool:
        return self.every > 0 and (iterations_done % self.every == 0 or iterations_done == self.iterations)

    def __call__(self, iterations_done: int, record: Mapping[str, Any]) -> TensorDict:
        """Evaluate ``record`` (the policy after ``iterations_done`` iterations): its per-seed means."""
        episodes = evaluate_record(record, self.env, exploration=self.exploration)
        self.rows.append(iterations_done, episodes.reshape(-1))
        means = summary(episodes, self.constraints)
        self.best.update(iterations_done, means, record)
        return means

    def state_dict(self) -> dict[str, Any]:
        return {"rows": self.rows.rows, "best": self.best.state_dict()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.rows.restore(state["rows"])
        self.best.load_state_dict(state["best"])
