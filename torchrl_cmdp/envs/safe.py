"""Constrained envs for neural policies, by name: the env plus its constraint transform (docs/neural.md §envs).

Each maker returns a ``TransformedEnv`` whose ``cost[..., K]`` is in cost form (``E[Σ_t c_t] ≤ d`` per
episode, the safe-RL convention) and whose observation is float32 (``DoubleToFloat``), optionally normalised
by TorchRL's ``VecNorm`` (running statistics, part of the env's ``state_dict``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torchrl.envs import DoubleToFloat, TransformedEnv, VecNorm

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.envs.cartpole import CartPoleCMDP
from torchrl_cmdp.transforms.constraints import ConstraintTransform, cartpole_constraints
from torchrl_cmdp.utils import check_count


def constraints_of(env: TransformedEnv) -> ConstraintSet:
    """The :class:`~torchrl_cmdp.constraints.ConstraintSet` declared by the env's constraint transform."""
    for transform in env.transform:
        if isinstance(transform, ConstraintTransform):
            return transform.constraints
    raise ValueError("the env has no ConstraintTransform: nothing declares its constraints.")


def make_cartpole(
    *,
    problems: int | None,
    envs_per_problem: int,
    budgets: Sequence[float] = (7.6, 6.6),
    max_episode_steps: int = 200,
    normalize_observations: bool = False,
    device: str | torch.device = "cpu",
) -> TransformedEnv:
    """``CartPoleCMDP`` of batch ``[problems, envs_per_problem]`` (or ``[envs_per_problem]``) with the paper's
    two constraints as indicator costs: steps in the position bands, steps with ``|θ| > 4°``; budgets per episode.
    """
    n = check_count(envs_per_problem, "envs_per_problem")
    batch = (n,) if problems is None else (check_count(problems, "problems"), n)
    budgets = [float(b) for b in budgets]
    for b in budgets:
        if not b >= 0:
            raise ValueError(f"env.budgets must be >= 0 (a budget of episode cost), got {budgets}.")
    base = CartPoleCMDP(batch_size=batch, max_episode_steps=max_episode_steps, device=device)
    env = TransformedEnv(base, cartpole_constraints(form="cost", thresholds=budgets))
    env.append_transform(DoubleToFloat(in_keys=["observation"]))
    if normalize_observations:
        env.append_transform(VecNorm(in_keys=["observation"], new_api=True, decay=0.99999))
    return env


#: name → maker; the recipe's ``env`` config group has one file per name.
SAFE_ENVS: dict[str, Callable[..., TransformedEnv]] = {"cartpole": make_cartpole}


def make_safe_env(name: str, **kwargs: Any) -> TransformedEnv:
    if name not in SAFE_ENVS:
        raise ValueError(f"unknown env {name!r}; choose one of {sorted(SAFE_ENVS)}.")
    return SAFE_ENVS[name](**kwargs)
