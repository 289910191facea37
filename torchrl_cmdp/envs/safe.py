"""Constrained envs for neural policies, by name: the env plus its constraint transform (docs/neural.md §envs).

Each maker returns a ``TransformedEnv`` whose ``cost[..., K]`` is in cost form (``E[Σ_t c_t] ≤ d`` per
episode, the safe-RL convention) and whose observation is float32 (``DoubleToFloat``), optionally normalised
by :class:`~torchrl_cmdp.transforms.RunningObservationNorm` (TorchRL's ``ObservationNorm`` with running
statistics refreshed by the trainer after each batch; part of the env's ``state_dict``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import torch
from torchrl.data import Composite, Unbounded
from torchrl.envs import DoubleToFloat, TransformedEnv

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.envs.cartpole import CartPoleCMDP
from torchrl_cmdp.transforms.constraints import ConstraintTransform, ControlEffort, SpeedLimit, cartpole_constraints
from torchrl_cmdp.transforms.normalization import RunningObservationNorm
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
    budgets: Sequence[float] = (7.6, 6.6),
    max_episode_steps: int = 200,
    normalize_observations: bool = False,
    device: str | torch.device = "cpu",
) -> TransformedEnv:
    """``CartPoleCMDP`` of batch ``[problems, envs_per_seed]`` (or ``[envs_per_seed]``) with the paper's
    two constraints as indicator costs: steps in the position bands, steps with ``|θ| > 4°``; budgets per episode.
    Torch-native, so the seeds of a run are one batch.
    """
    n = check_count(envs_per_seed, "envs_per_seed")
    batch = (n,) if problems is None else (check_count(problems, "problems"), n)
    base = CartPoleCMDP(batch_size=batch, max_episode_steps=max_episode_steps, device=device)
    env = TransformedEnv(base, cartpole_constraints(form="cost", thresholds=_check_budgets(budgets, 2)))
    return _finish(env, normalize_observations)


#: Safety-Gymnasium's velocity tasks (v1 thresholds): gymnasium env, v_max, speed in the x-y plane (else x).
VELOCITY_TASKS: dict[str, tuple[str, float, bool]] = {
    "halfcheetah": ("HalfCheetah-v4", 3.2096, False),
    "hopper": ("Hopper-v4", 0.7402, False),
    "walker2d": ("Walker2d-v4", 2.3415, False),
    "ant": ("Ant-v4", 2.6222, True),
    "humanoid": ("Humanoid-v4", 1.4149, True),
    "swimmer": ("Swimmer-v4", 0.2282, False),
}


def make_velocity_task(
    *,
    problems: int | None,
    task: str,
    envs_per_seed: int,
    budgets: Sequence[float] = (25.0,),
    v_max: float | None = None,
    effort_threshold: float | None = None,
    normalize_observations: bool = True,
    device: str | torch.device = "cpu",  # noqa: ARG001 - gymnasium envs stay on the CPU
) -> TransformedEnv:
    """A velocity-constrained MuJoCo task: ``envs_per_seed`` gymnasium envs in one ``SyncVectorEnv`` (one
    process, TorchRL resets the finished ones), ``cost_0 = 1[v > v_max]`` from ``info["x_velocity"]`` (and
    ``y_velocity`` for Ant/Humanoid), 1000-step episodes, budget 25; with ``effort_threshold`` a second cost
    ``1[‖a‖² > effort_threshold]`` (``budgets`` then has two entries). One seed per run (not torch-native).
    """
    if task not in VELOCITY_TASKS:
        raise ValueError(f"unknown velocity task {task!r}; choose one of {sorted(VELOCITY_TASKS)}.")
    if problems not in (None, 1):
        raise ValueError(
            f"env {task}_velocity runs one seed per job (gymnasium envs), got {problems} seeds: "
            "use a multirun, e.g. -m seeds=[1],[2],[3]."
        )
    try:
        import gymnasium as gym
        import mujoco  # noqa: F401
    except ImportError as error:
        raise ValueError(f"the velocity tasks need MuJoCo: pip install 'gymnasium[mujoco]==1.4.0' ({error}).") from None
    from torchrl.envs import GymWrapper
    from torchrl.envs.libs.gym import default_info_dict_reader

    env_id, default_v_max, planar = VELOCITY_TASKS[task]
    budgets = _check_budgets(budgets, 1 if effort_threshold is None else 2)
    signals = [SpeedLimit(default_v_max if v_max is None else float(v_max), budgets[0], planar)]
    if effort_threshold is not None:
        signals.append(ControlEffort(float(effort_threshold), budgets[1]))
    n = check_count(envs_per_seed, "envs_per_seed")
    vector = gym.vector.SyncVectorEnv(
        [functools.partial(gym.make, env_id) for _ in range(n)], autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )
    base = GymWrapper(vector, device="cpu")  # gymnasium steps on the CPU; the collector moves data to the policy
    velocity_keys = ["x_velocity", "y_velocity"] if planar else ["x_velocity"]
    spec = Composite(
        {k: Unbounded(shape=base.batch_size, dtype=torch.float64) for k in velocity_keys}, shape=base.batch_size
    )
    base.set_info_dict_reader(default_info_dict_reader(velocity_keys, spec=spec))
    env = TransformedEnv(base, ConstraintTransform(signals))
    return _finish(env, normalize_observations)


def _check_budgets(budgets: Sequence[float], n: int) -> list[float]:
    values = [float(b) for b in budgets]
    if len(values) != n or not all(b >= 0 for b in values):
        raise ValueError(f"env.budgets must be {n} value(s) >= 0 (episode-cost budgets), got {list(budgets)}.")
    return values


def _finish(env: TransformedEnv, normalize_observations: bool) -> TransformedEnv:
    env.append_transform(DoubleToFloat(in_keys=["observation"]))
    if normalize_observations:
        env.append_transform(RunningObservationNorm(env.observation_spec["observation"].shape[-1]))
    return env


#: name → maker; the recipe's ``env`` config group has one file per name.
SAFE_ENVS: dict[str, Callable[..., TransformedEnv]] = {"cartpole": make_cartpole, "velocity": make_velocity_task}


def make_safe_env(name: str, **kwargs: Any) -> TransformedEnv:
    if name not in SAFE_ENVS:
        raise ValueError(f"unknown env maker {name!r}; choose one of {sorted(SAFE_ENVS)}.")
    try:
        return SAFE_ENVS[name](**kwargs)
    except TypeError as error:  # an env setting the maker does not take
        raise ValueError(f"env maker {name!r}: {error}") from None
