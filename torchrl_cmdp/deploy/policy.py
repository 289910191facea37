"""A trained neural policy as a TorchRL module: recorded from a live run, saved, and rebuilt from its file
(docs/conventions.md §policy files).

The record holds the actor's parameters as trained (one stacked network per seed), the observation statistics of
the run's :class:`~torchrl_cmdp.transforms.RunningObservationNorm` and what rebuilds both (network, action spec,
env settings). :func:`build_policy` rebuilds either the stacked policy of several seeds, for an env of batch
``[seeds, envs]``, or one seed's plain policy, for an env of batch ``[envs]``; the observation normalisation is the
policy's first module (:class:`ObservationScaler`: ``(x − loc) / scale``), so the env it runs on is the task without
it (:func:`~torchrl_cmdp.deploy.env.load_env`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Categorical, OneHot, TensorSpec
from torchrl.modules import ProbabilisticActor

from torchrl_cmdp.io.policy import PolicyFileError, read_policy, save_policy
from torchrl_cmdp.modules.networks import make_actor
from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDual, observation_norm

#: the key the policy's normalisation writes and its actor reads (the env's own ``observation`` stays raw)
NORMALIZED_KEY = "observation_normalized"


class ObservationScaler(nn.Module):
    """``(x − loc) / scale``: TorchRL's ``ObservationNorm`` in standard-normal form, as a module of the policy.

    ``loc``/``scale`` are ``[D]`` for one seed or ``[P, 1, D]`` for ``P`` stacked seeds (broadcast over
    ``[P, N, D]``), as :class:`~torchrl_cmdp.transforms.RunningObservationNorm` holds them."""

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("loc", loc.detach().clone())
        self.register_buffer("scale", scale.detach().clone())

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return (observation - self.loc) / self.scale


def spec_record(spec: TensorSpec) -> dict[str, Any]:
    """An action spec as plain values (a policy file holds no TorchRL objects): its kind, size and bounds."""
    if isinstance(spec, Bounded):
        dim = spec.shape[-1]
        return {
            "kind": "bounded",
            "dim": int(dim),
            "low": spec.space.low.reshape(-1, dim)[0].clone(),
            "high": spec.space.high.reshape(-1, dim)[0].clone(),
        }
    if isinstance(spec, (Categorical, OneHot)):
        return {"kind": "onehot" if isinstance(spec, OneHot) else "categorical", "n": int(spec.space.n)}
    raise ValueError(f"a saved policy needs a Bounded, Categorical or OneHot action spec, got {type(spec).__name__}.")


def spec_from_record(record: Mapping[str, Any], batch: Sequence[int]) -> TensorSpec:
    """The action spec of :func:`spec_record` for an env of batch ``batch``."""
    batch = tuple(batch)
    if record["kind"] == "bounded":
        dim = record["dim"]
        low, high = (record[k].expand(*batch, dim).clone() for k in ("low", "high"))
        return Bounded(low, high, shape=(*batch, dim), dtype=record["low"].dtype)
    if record["kind"] == "onehot":
        return OneHot(record["n"], shape=(*batch, record["n"]))
    return Categorical(record["n"], shape=batch)


def _copied(value: Any) -> Any:
    """``value`` with every tensor in it detached and cloned (a rule's extra state may be an optimiser's state
    dict: tensors in dicts and lists)."""
    if torch.is_tensor(value):
        return value.detach().clone()
    if isinstance(value, Mapping):
        return {k: _copied(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_copied(v) for v in value)
    return value


def policy_record(
    actor: ProbabilisticActor,
    observation_norm: nn.Module | None,
    *,
    seeds: Sequence[int],
    batched: bool,
    observation_dim: int,
    action_spec: TensorSpec,
    network: Mapping[str, Any],
    env: Mapping[str, Any],
    multiplier: Mapping[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """A live neural policy as the ``(state, config)`` of a policy file (:func:`~torchrl_cmdp.io.policy.save_policy`):
    the actor's parameters (cloned), the normalisation's ``loc``/``scale`` (``None`` without one), the multiplier's
    state; the network and env settings, the observation size and the action spec."""
    state = {
        "actor": {k: v.detach().clone() for k, v in actor.state_dict().items()},
        "observation_norm": None
        if observation_norm is None
        else {"loc": observation_norm.loc.detach().clone(), "scale": observation_norm.scale.detach().clone()},
        "multiplier": {} if multiplier is None else {k: _copied(v) for k, v in multiplier.items()},
    }
    config = {
        "seeds": [int(s) for s in seeds],
        "batched": bool(batched),
        "observation_dim": int(observation_dim),
        "action_spec": spec_record(action_spec),
        "network": {
            "num_cells": [int(c) for c in network["num_cells"]],
            "activation": str(network["activation"]),
            "distribution": str(network["distribution"]),
            "init_std": float(network["init_std"]),
        },
        "env": dict(env),
    }
    return state, config


def select_seeds(record: Mapping[str, Any], seed: int | Sequence[int] | None) -> tuple[list[int], bool]:
    """The positions of ``seed`` among the record's seeds (``None``: all) and whether one plain policy is asked for
    (an ``int``); a seed the run does not have is one line naming both."""
    seeds = list(record["seeds"])
    wanted = seeds if seed is None else [seed] if isinstance(seed, int) else list(seed)
    missing = [s for s in wanted if s not in seeds]
    if missing or not wanted:
        raise ValueError(f"seed(s) {missing or wanted} not in this run: its seeds are {seeds}.")
    return [seeds.index(s) for s in wanted], isinstance(seed, int)


def build_policy(record: Mapping[str, Any], seed: int | Sequence[int] | None = None) -> TensorDictSequential:
    """The TorchRL module of a neural policy record: ``ObservationScaler`` (when the run normalised observations)
    then the ``ProbabilisticActor``, with the record's parameters.

    ``seed`` an ``int``: that seed's plain policy (env batch ``[envs]``); a list or ``None`` (every seed): the
    stacked policy of those seeds, in that order (env batch ``[seeds, envs]``). The actor follows TorchRL's
    exploration type: ``set_exploration_type(ExplorationType.DETERMINISTIC)`` gives the mean action (the mode of a
    categorical one), ``RANDOM`` a sample.
    """
    if record.get("kind") != "neural":
        raise PolicyFileError(f"a {record.get('kind')} policy is not a neural network: build_policy reads neural ones.")
    config, state = record["config"], record["state"]
    positions, plain = select_seeds(record, seed)
    if not config["batched"]:
        plain = True  # a user's env of batch [envs]: the run's one network is plain already
    norm = state["observation_norm"]
    key = NORMALIZED_KEY if norm is not None else "observation"
    net = config["network"]
    chosen = [record["seeds"][p] for p in positions]
    with torch.random.fork_rng(devices=[]):  # a plain network's init draws from torch's generator: leave it alone
        actor = make_actor(
            config["observation_dim"],
            spec_from_record(config["action_spec"], () if plain else (len(chosen), 1)),
            num_cells=net["num_cells"],
            activation=net["activation"],
            distribution=net["distribution"],
            init_std=net["init_std"],
            seeds=None if plain else chosen,
            observation_key=key,
        )
    actor.load_state_dict(_sliced(state["actor"], actor, positions, plain, config["batched"]))
    if norm is None:
        return TensorDictSequential(actor)
    loc, scale = (_sliced_stat(norm[k], positions, plain, config["batched"]) for k in ("loc", "scale"))
    scaler = TensorDictModule(ObservationScaler(loc, scale), in_keys=["observation"], out_keys=[NORMALIZED_KEY])
    return TensorDictSequential(scaler, actor)


def _sliced(
    saved: Mapping[str, torch.Tensor], actor: nn.Module, positions: list[int], plain: bool, batched: bool
) -> dict[str, torch.Tensor]:
    """The saved (stacked) actor parameters for the chosen seeds: ``[P, …] → [len(positions), …]``, or for one plain
    network seed ``p``'s slice with each stacked ``ProblemLinear`` weight ``[in, out]`` transposed to
    ``nn.Linear``'s ``[out, in]``."""
    if not batched:
        return dict(saved)
    linear_weights = {f"{name}.weight" for name, m in actor.named_modules() if isinstance(m, nn.Linear)}
    out = {}
    for name, value in saved.items():
        if plain:
            value = value[positions[0]]
            out[name] = value.T.contiguous() if name in linear_weights else value.clone()
        else:
            out[name] = value[positions].clone()
    return out


def _sliced_stat(value: torch.Tensor, positions: list[int], plain: bool, batched: bool) -> torch.Tensor:
    """The normalisation statistic for the chosen seeds: ``[P, 1, D] → [D]`` (one seed) or ``[p, 1, D]``."""
    if not batched:
        return value
    return value[positions[0]].reshape(-1) if plain else value[positions]


def policy_path(run_dir: str | os.PathLike, which: str = "policy") -> Path:
    """``<run_dir>/policy.pt`` (the final policy) or ``best_policy.pt`` (``which="best_policy"``: each seed's best
    feasible evaluated policy, docs/conventions.md §evaluation)."""
    if which not in ("policy", "best_policy"):
        raise ValueError(f"policy must be 'policy' or 'best_policy', got {which!r}.")
    return Path(run_dir) / f"{which}.pt"


def load_policy(
    run_dir: str | os.PathLike, seed: int | Sequence[int] | None = None, *, policy: str = "policy"
) -> TensorDictSequential:
    """The trained policy of a run directory as a TorchRL module ready for
    ``load_env(run_dir, seed=seed).rollout(max_steps, policy)`` (observation normalisation included).

    Args:
        run_dir: a ``recipes/safe_control.py`` run directory.
        seed: one seed (its plain policy), a list of seeds or ``None`` (the stacked policy of those / all seeds).
        policy: ``"policy"`` (the final one, ``policy.pt``) or ``"best_policy"`` (``best_policy.pt``).
    """
    return build_policy(read_policy(policy_path(run_dir, policy), kind="neural"), seed)


def deterministic_actions(policy: TensorDictSequential, observation: torch.Tensor) -> torch.Tensor:
    """The policy's deterministic action for each row of ``observation`` ``[..., D]`` (the mean, or the mode)."""
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    td = TensorDict(observation=observation, batch_size=observation.shape[:-1])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return policy(td).get("action")


class PolicySaver:
    """The run's policy file (docs/conventions.md §policy files): the actor's stacked parameters, the observation
    statistics and what rebuilds both and the env, written as ``policy.pt`` at every checkpoint and at the end.


    Args:
        run: the run whose actor, observation statistics and multiplier are saved.
        network, env: the run's ``network`` and ``env`` settings (what rebuilds the actor and the env).
        fingerprint: the run's (docs/conventions.md §fingerprint).
        run_dir: where ``policy.pt`` goes (``None``: nowhere; :meth:`record` still gives the entries).
    """

    def __init__(
        self,
        run: OnPolicyPrimalDual,
        network: Mapping[str, Any],
        env: Mapping[str, Any],
        fingerprint: str,
        run_dir: Path | None,
    ) -> None:
        self.run, self.network, self.env, self.fingerprint = run, dict(network), dict(env), fingerprint
        self.path = None if run_dir is None else Path(run_dir) / "policy.pt"

    def record(self) -> dict:
        """The current policy as a policy file's entries (``kind``, ``seeds``, ``state``, ``config``)."""
        env = self.run.env
        state, config = policy_record(
            self.run.actor.actor,
            observation_norm(env),
            seeds=self.run.seeds,
            batched=env.batch_dims == 2,
            observation_dim=env.observation_spec["observation"].shape[-1],
            action_spec=env.action_spec,
            network=self.network,
            env=self.env,
            multiplier=self.run.multiplier.state_dict(),
        )
        return {
            "kind": "neural",
            "seeds": self.run.seeds,
            "state": state,
            "config": config,
            "fingerprint": self.fingerprint,
        }

    def save(self, iteration: int) -> None:
        if self.path is not None:
            save_policy(self.path, iteration=iteration, **self.record())
