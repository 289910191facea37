"""A run's env rebuilt from its policy file: the task with its constraint transform, without the observation
normalisation (the loaded policy carries it; docs/conventions.md §policy files)."""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from torchrl.envs import EnvBase

from torchrl_cmdp.deploy.policy import policy_path, select_seeds
from torchrl_cmdp.envs.safe import make_safe_env
from torchrl_cmdp.io.policy import read_policy
from torchrl_cmdp.utils import check_count

#: env settings of a run's config that are the recipe's, not the env maker's
RECIPE_ENV_KEYS = ("name", "maker", "_target_", "steps_per_env", "eval_every")


def env_maker(env: Mapping[str, Any]) -> Callable[..., EnvBase]:
    """The maker a run's env settings name: ``_target_`` (``"module.function"``, a user's maker), else the library's
    ``maker`` (:func:`~torchrl_cmdp.envs.safe.make_safe_env`)."""
    target = env.get("_target_")
    if target:
        module, _, name = str(target).rpartition(".")
        if not module:
            raise ValueError(f"env._target_ must be 'module.function', got {target!r}.")
        return getattr(importlib.import_module(module), name)
    return lambda **kwargs: make_safe_env(env["maker"], **kwargs)


def env_settings(env: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a run's env maker is called with (its config less :data:`RECIPE_ENV_KEYS`)."""
    return {k: v for k, v in env.items() if k not in RECIPE_ENV_KEYS}


def make_task_env(
    env: Mapping[str, Any], *, problems: int | None, envs_per_seed: int, normalize_observations: bool, **extra: Any
) -> EnvBase:
    """The env of a run's env settings: ``problems`` seeds (``None``: batch ``[envs]``) of ``envs_per_seed`` envs."""
    settings = {
        **env_settings(env),
        "envs_per_seed": check_count(envs_per_seed, "envs_per_seed"),
        "normalize_observations": normalize_observations,
        **extra,
    }
    return env_maker(env)(problems=problems, device=torch.device("cpu"), **settings)


def load_env(
    run_dir: str | os.PathLike,
    seed: int | Sequence[int] | None = None,
    *,
    envs_per_seed: int = 1,
    policy: str = "policy",
) -> EnvBase:
    """The env a run trained on, rebuilt from its policy file, for :func:`~torchrl_cmdp.deploy.policy.load_policy`'s
    module of the same ``seed``: batch ``[envs_per_seed]`` for one seed (an ``int``), ``[seeds, envs_per_seed]`` for
    a list or ``None`` (every seed). Its ``cost[..., K]`` and constraint declaration are the run's
    (:func:`~torchrl_cmdp.envs.safe.constraints_of`); its observations are raw (the policy normalises them)."""
    record = read_policy(policy_path(run_dir, policy), kind="neural")
    positions, plain = select_seeds(record, seed)
    batched = record["config"]["batched"]
    env = make_task_env(
        record["config"]["env"],
        problems=None if plain or not batched else len(positions),
        envs_per_seed=envs_per_seed,
        normalize_observations=False,
    )
    return check_observation_size(env, record)


def check_observation_size(env: EnvBase, record: Mapping[str, Any]) -> EnvBase:
    """``env`` if its observations have the size the policy of ``record`` reads, else one line naming both."""
    observation_dim = env.observation_spec["observation"].shape[-1]
    if observation_dim != record["config"]["observation_dim"]:
        raise ValueError(
            f"the env's observation size {observation_dim} differs from the policy's "
            f"{record['config']['observation_dim']} (env {record['config']['env'].get('name')!r})."
        )
    return env
