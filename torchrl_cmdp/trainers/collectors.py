"""TorchRL's collectors for on-policy batches: one process, worker processes or Ray (docs/scaling.md)."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Literal

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import BaseCollector, Collector, MultiSyncCollector
from torchrl.envs import EnvBase

from torchrl_cmdp.utils import check_count, unreachable_ray_address

CollectorKind = Literal["single", "multi", "ray"]
#: what every collector here shares: endless batches, the envs reset at each batch
_ON_POLICY = {"total_frames": -1, "reset_at_each_iter": True}
#: a one-process collector's: no trajectory ids — nothing here reads TorchRL's ``("collector", "traj_ids")``, whose
#: update at every env step costs ~7 % of a HalfCheetah collector step (docs/neural.md §speed; TorchRL 0.14.1's
#: ``MultiSyncCollector`` has no such option)
_NO_TRAJ_IDS = {"track_traj_ids": False}


def make_collector(
    kind: CollectorKind,
    env: EnvBase | Callable[[], EnvBase],
    actor: TensorDictModuleBase,
    *,
    frames_per_batch: int,
    workers: int = 1,
    env_dim: int = 0,
    device: torch.device | str = "cpu",
    ray_address: str | None = None,
) -> BaseCollector:
    """TorchRL's collector of ``kind`` for on-policy batches of ``frames_per_batch`` frames, envs reset at each
    batch; the policy's weights reach the workers through TorchRL's own weight updaters
    (``collector.update_policy_weights_()``).

    * ``single``: ``Collector`` on ``env`` (an env or a factory);
    * ``multi``: ``MultiSyncCollector`` over ``workers`` processes, each running ``env()`` (``N / workers`` envs
      per problem), batches concatenated along the env dim ``env_dim``;
    * ``ray``: ``RayCollector`` with ``workers`` remote collectors (``ray_address``: an existing cluster, else a
      local Ray instance); batches stacked by worker (the trainer folds them back).

    Seeds: the env streams are seeded through ``collector.set_seed``; in ``multi`` and ``ray`` the actions are
    sampled in the workers with their own generators, so those runs are not bit-reproducible (docs/scaling.md).
    """
    check_count(workers, "collector.workers")
    if kind == "single":
        return Collector(
            env, actor, frames_per_batch=frames_per_batch, policy_device=device, storing_device=device,
            auto_register_policy_transforms=False, **_ON_POLICY, **_NO_TRAJ_IDS,
        )  # fmt: skip
    if kind not in ("multi", "ray"):
        raise ValueError(f"collector.kind must be 'single', 'multi' or 'ray', got {kind!r}.")
    if not callable(env) or isinstance(env, EnvBase):
        raise ValueError(f"collector.kind={kind} needs an env factory (env_maker), not an env instance.")
    if frames_per_batch % workers:
        raise ValueError(f"collector.workers ({workers}) must divide the frames per batch ({frames_per_batch}).")
    if kind == "multi":
        return MultiSyncCollector(
            [env] * workers, actor, frames_per_batch=frames_per_batch, cat_results=env_dim, storing_device=device,
            auto_register_policy_transforms=False, **_ON_POLICY,
        )  # fmt: skip
    return _ray_collector(env, actor, frames_per_batch, workers, ray_address)


def _ray_collector(
    env: Callable[[], EnvBase],
    actor: TensorDictModuleBase,
    frames_per_batch: int,
    workers: int,
    ray_address: str | None,
) -> BaseCollector:
    """``RayCollector`` with ``workers`` remote collectors of one process each."""
    try:
        from torchrl.collectors.distributed import RayCollector
        from torchrl.collectors.weight_update import RayWeightUpdater
    except ImportError as error:  # pragma: no cover - torchrl ships it; ray itself is the extra
        raise ValueError(f"collector.kind=ray needs the Ray extra: pip install -e '.[ray]' ({error})") from None
    if importlib.util.find_spec("ray") is None:
        raise ValueError("collector.kind=ray needs the Ray extra: pip install -e '.[ray]'.")
    problem = unreachable_ray_address(ray_address, "collector.ray_address") if ray_address else None
    if problem:
        raise ValueError(problem)
    # TorchRL's RayWeightUpdater ships the weights through Ray's object store: it works wherever Ray does (the
    # default RayWeightSyncScheme opens a torch.distributed group at the host name's address instead)
    updater = RayWeightUpdater(policy_weights=TensorDict.from_module(actor).data, remote_collectors=[])
    collector = RayCollector(
        [env] * workers,
        actor,
        frames_per_batch=frames_per_batch,  # RayCollector splits it between its collectors
        num_collectors=workers,
        sync=True,
        collector_class=Collector,
        collector_kwargs={"auto_register_policy_transforms": False, **_NO_TRAJ_IDS},
        # no address: a local Ray instance on the loopback interface
        ray_init_config={"address": ray_address}
        if ray_address
        else {"num_cpus": workers, "_node_ip_address": "127.0.0.1"},
        remote_configs={"num_cpus": 1, "num_gpus": 0},
        total_frames=2**62,  # RayCollector does not read -1 as endless
        reset_at_each_iter=True,
        weight_updater=updater,
    )
    # the updater exists before the collector that makes its remote collectors: it learns them here (TorchRL 0.14.1
    # keeps one batch count per remote collector and has no setter for either)
    updater.remote_collectors = collector.remote_collectors
    updater._batches_since_weight_update = [0] * len(collector.remote_collectors)
    return collector


def collector_kind(collector: BaseCollector) -> CollectorKind:
    """``"single"``, ``"multi"`` or ``"ray"``: which of :func:`make_collector`'s kinds ``collector`` is."""
    if isinstance(collector, MultiSyncCollector):
        return "multi"
    if type(collector).__name__ == "RayCollector":  # not imported unless used: Ray is an extra
        return "ray"
    return "single"
