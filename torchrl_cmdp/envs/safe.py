"""Constrained envs for neural policies, by name: the env plus its constraint transform (docs/neural.md §envs).

Each maker returns a ``TransformedEnv`` whose ``cost[..., K]`` is in cost form (``E[Σ_t c_t] ≤ d`` per
episode, the safe-RL convention; CartPole also offers the paper's utility form, ``≥ b``) and whose observation is
float32 (``DoubleToFloat``), optionally normalised by :class:`~torchrl_cmdp.transforms.RunningObservationNorm`
(TorchRL's ``ObservationNorm`` with running statistics refreshed by the trainer after each batch; part of the env's
``state_dict``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torchrl.envs import TransformedEnv

from torchrl_cmdp.constraints import ConstraintSet, Sense
from torchrl_cmdp.envs.cartpole import CartPoleCMDP
from torchrl_cmdp.envs.gym import (
    INFO_PREFIX,
    check_budgets,
    check_gym_id,
    finish_observations,
    make_gym_cmdp,
    velocity_signals,
)
from torchrl_cmdp.transforms.constraints import ConstraintTransform, InfoCost, cartpole_constraints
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
    envs_per_seed: int,
    budgets: Sequence[float],
    max_episode_steps: int,
    normalize_observations: bool,
    sense: Sense = "cost",
    device: str | torch.device = "cpu",
) -> TransformedEnv:
    """``CartPoleCMDP`` of batch ``[problems, envs_per_seed]`` (or ``[envs_per_seed]``) with the paper's
    two constraints, thresholds on the undiscounted episode sum. Torch-native, so the seeds of a run are one batch.

    ``sense="cost"``: indicator costs (steps in the position bands, steps with ``|θ| > 4°``), ``E[C_k] ≤ d_k``.
    ``sense="utility"``: the paper's utilities (steps outside the bands, steps with ``|θ| ≤ 4°``), ``E[U_k] ≥ b_k``;
    a shorter episode then lowers ``U_k``, where it lowers ``C_k`` in cost form (docs/neural.md §envs).
    """
    n = check_count(envs_per_seed, "envs_per_seed")
    batch = (n,) if problems is None else (check_count(problems, "problems"), n)
    if sense not in ("cost", "utility"):
        raise ValueError(f"env.sense must be 'cost' or 'utility', got {sense!r}.")
    base = CartPoleCMDP(batch_size=batch, max_episode_steps=max_episode_steps, device=device)
    env = TransformedEnv(base, cartpole_constraints(form=sense, thresholds=check_budgets(budgets, 2)))
    return finish_observations(env, normalize_observations)


#: The velocity tasks by name: their gymnasium ids (thresholds in :data:`~torchrl_cmdp.envs.gym.VELOCITY_THRESHOLDS`).
VELOCITY_TASKS: dict[str, str] = {
    "halfcheetah": "HalfCheetah-v4",
    "hopper": "Hopper-v4",
    "walker2d": "Walker2d-v4",
    "ant": "Ant-v4",
    "humanoid": "Humanoid-v4",
    "swimmer": "Swimmer-v4",
}


def make_gym(
    *,
    problems: int | None,
    id: str,  # noqa: A002 - the config's name for a gymnasium id
    cost: str,
    envs_per_seed: int,
    budgets: Sequence[float],
    normalize_observations: bool,
    v_max: float | None = None,
    effort_threshold: float | None = None,
    max_episode_steps: int | None = None,
    render_mode: str | None = None,
    device: str | torch.device = "cpu",  # noqa: ARG001 - gymnasium envs stay on the CPU
) -> TransformedEnv:
    """The recipe's ``env=gym``: any gymnasium ``id`` with its cost (docs/neural.md §bring your own env).

    ``cost="velocity"``: Safety-Gymnasium's velocity cost (:func:`~torchrl_cmdp.envs.gym.velocity_signals`; with
    ``effort_threshold`` a second, control-effort cost); ``cost="info:<key>"``: the ``info[<key>]`` the env reports
    (:class:`~torchrl_cmdp.transforms.InfoCost`), one budget. With ``problems``, the seeds of a run are one batch
    ``[problems, envs_per_seed]`` (one vector env of ``problems × envs_per_seed`` copies, each seed's envs seeded
    from its own seed). ``render_mode`` is gymnasium's (``"rgb_array"`` for a video, docs/conventions.md §video).
    """
    check_gym_id(id)
    if cost == "velocity":
        signals, info_keys = velocity_signals(id, budgets, v_max, effort_threshold)
    elif cost.startswith("info:") and cost[len("info:") :]:
        key = cost[len("info:") :]
        signals, info_keys = [InfoCost(INFO_PREFIX + key, check_budgets(budgets, 1)[0], name=key)], [key]
    else:
        raise ValueError(f"env.cost must be 'velocity' or 'info:<key>' (e.g. info:cost), got {cost!r}.")
    return make_gym_cmdp(
        id,
        signals,
        envs=envs_per_seed,
        problems=problems,
        normalize_observations=normalize_observations,
        info_keys=info_keys,
        max_episode_steps=max_episode_steps,
        **({} if render_mode is None else {"render_mode": render_mode}),
    )


def make_velocity_task(*, task: str, **kwargs: Any) -> TransformedEnv:
    """A velocity-constrained MuJoCo task by name: :func:`make_gym` with ``cost="velocity"`` on its gymnasium id
    (``halfcheetah`` → ``HalfCheetah-v4``, 1000-step episodes, ``cost_0 = 1[v > v_max]``, budget 25)."""
    if task not in VELOCITY_TASKS:
        raise ValueError(f"unknown velocity task {task!r}; choose one of {sorted(VELOCITY_TASKS)}.")
    try:
        import mujoco  # noqa: F401
    except ImportError as error:
        raise ValueError(f"the velocity tasks need MuJoCo: pip install 'gymnasium[mujoco]==1.4.0' ({error}).") from None
    return make_gym(id=VELOCITY_TASKS[task], cost="velocity", **kwargs)


#: name → maker; the recipe's ``env`` config group has one file per name.
SAFE_ENVS: dict[str, Callable[..., TransformedEnv]] = {
    "cartpole": make_cartpole,
    "velocity": make_velocity_task,
    "gym": make_gym,
}


def make_safe_env(name: str, **kwargs: Any) -> TransformedEnv:
    if name not in SAFE_ENVS:
        raise ValueError(f"unknown env maker {name!r}; choose one of {sorted(SAFE_ENVS)}.")
    try:
        return SAFE_ENVS[name](**kwargs)
    except TypeError as error:  # an env setting the maker does not take
        raise ValueError(f"env maker {name!r}: {error}") from None
