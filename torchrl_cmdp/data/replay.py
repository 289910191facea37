"""TorchRL's replay buffer over transitions of every seed at once, sampled per seed (docs/off_policy.md §replay).

A stored element is one time step of one env of **every** seed: a TensorDict of batch ``[P]``. The collector's
``[P, N, T]`` batch goes in as ``N·T`` elements (:func:`as_elements`), so the seeds share one ``LazyTensorStorage``
and one write cursor, and seed ``p``'s transitions are column ``p`` of it. :class:`PerSeedSampler` draws each seed's
``B`` row indices from that seed's own stream and returns a ``[P, B]`` batch: a seed's replay never depends on the
other seeds of the batch (docs/conventions.md §seeds). :class:`PerSeedStorage` reads those ``(rows, seeds)`` pairs
with one flat gather per stored key.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase, is_tensor_collection
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage

from torchrl_cmdp.streams import ProblemNoise
from torchrl_cmdp.utils import check_count


class PerSeedSampler(Sampler):
    """Uniform indices with replacement, ``B`` per seed, each seed's from its own stream: ``(rows[P, B], seeds[P,
    B])`` into a storage whose elements are ``[P]``-batched. The streams are reseeded by :meth:`seed_problems` and
    are in :meth:`state_dict`."""

    def __init__(self, n_seeds: int) -> None:
        self.streams = ProblemNoise(check_count(n_seeds, "n_seeds"))

    def seed_problems(self, seeds: Sequence[int]) -> None:
        self.streams.seed_problems(seeds)

    def sample(self, storage: Storage, batch_size: int) -> tuple[tuple[torch.Tensor, torch.Tensor], dict]:
        if len(storage) == 0:
            raise RuntimeError("cannot sample from an empty replay buffer.")
        rows = self.streams.randint(len(storage), (batch_size,))
        columns = torch.arange(rows.shape[0]).unsqueeze(-1).expand_as(rows)
        return (rows, columns), {}

    def state_dict(self) -> dict[str, Any]:
        return {"rng_states": self.streams.rng_states.clone()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.streams.rng_states.copy_(state_dict["rng_states"])

    def _empty(self) -> None:
        return

    def dumps(self, path) -> None:  # the streams travel in state_dict (the run's checkpoint)
        return

    def loads(self, path) -> None:
        return


class PerSeedStorage(LazyTensorStorage):
    """TorchRL's ``LazyTensorStorage`` whose elements are ``[P]``-batched, read at :class:`PerSeedSampler`'s
    ``(rows[P, B], seeds[P, B])`` pairs as one ``index_select`` per stored key on its ``[capacity · P, ...]`` view:
    element ``(r, p)`` is entry ``r · P + p``. It returns what TorchRL's ``storage[rows, seeds]`` returns, bit for bit,
    without first slicing the filled part and indexing every key with two index tensors (an update 1.04–1.07× faster:
    docs/off_policy.md §compute). Any other index is TorchRL's own ``get``."""

    def get(self, index: Any) -> Any:
        if not (isinstance(index, tuple) and len(index) == 2 and self.initialized):
            return super().get(index)
        storage = self._storage
        rows, seeds = index
        if not (is_tensor_collection(storage) and torch.is_tensor(rows) and torch.is_tensor(seeds)):
            return super().get(index)
        if rows.numel() and int(rows.max()) >= len(self):
            raise IndexError(f"replay rows up to {int(rows.max())} asked of a buffer holding {len(self)}.")
        width = storage.shape[1]
        flat = (rows * width + seeds).reshape(-1)
        return storage.apply(  # the indices go where each key lives (the sampler draws them on the CPU)
            lambda leaf: leaf.flatten(0, 1).index_select(0, flat.to(leaf.device)).unflatten(0, rows.shape),
            batch_size=rows.shape,
        )


def make_replay_buffer(
    capacity: int, n_seeds: int, batch_size: int, *, names: tuple[str, str] = ("replay.capacity", "replay.batch_size")
) -> TensorDictReplayBuffer:
    """TorchRL's ``TensorDictReplayBuffer`` on a :class:`PerSeedStorage` of ``capacity`` time steps (of every seed),
    sampled ``batch_size`` transitions per seed by :class:`PerSeedSampler`. ``names``: what a bad ``capacity`` or
    ``batch_size`` is called in the error (a recipe's setting names)."""
    capacity_name, batch_name = names
    capacity = check_count(capacity, capacity_name)
    batch_size = check_count(batch_size, batch_name)
    if batch_size > capacity:
        raise ValueError(f"{batch_name} ({batch_size}) must be at most {capacity_name} ({capacity}).")
    return TensorDictReplayBuffer(
        storage=PerSeedStorage(capacity), sampler=PerSeedSampler(n_seeds), batch_size=batch_size
    )


def as_elements(batch: TensorDictBase, problem_dims: int = 1) -> TensorDictBase:
    """A collector batch ``[P, N, T]`` as ``N·T`` storage elements of batch ``[P]`` (time-major within each env)."""
    if problem_dims != 1:
        raise ValueError(f"the replay buffer stores one seed dim, got problem_dims={problem_dims}.")
    flat = batch.reshape(batch.shape[0], -1)
    return flat.transpose(0, 1)
