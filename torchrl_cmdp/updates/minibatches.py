"""Minibatches that keep the seeds apart: every minibatch holds every seed, each seed in its own order
(docs/conventions.md §seeds)."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import torch
from tensordict import TensorDictBase

from torchrl_cmdp.utils import check_count


class PerSeedMinibatches:
    """``[*P, minibatch_size]`` minibatches of a batch ``[*P, M]``: one permutation of ``M`` per seed, drawn from the
    seed's own generator (:meth:`seed`; TorchRL's samplers draw one index set for the whole storage, which would tie
    the seeds' orders together). The samples are gathered in that order once per pass and the minibatches are its
    consecutive slices.

    Args:
        minibatch_size: samples per seed in a minibatch; must divide ``samples_per_problem``.
        samples_per_problem: ``M = N·T``, the samples of each seed per iteration.
    """

    def __init__(self, minibatch_size: int, samples_per_problem: int) -> None:
        self.minibatch_size = check_count(minibatch_size, "minibatch_size")
        self.samples_per_problem = check_count(samples_per_problem, "samples_per_problem")
        if self.samples_per_problem % self.minibatch_size:
            raise ValueError(
                f"minibatch_size ({self.minibatch_size}) must divide the samples per problem and iteration "
                f"(envs × steps_per_env = {self.samples_per_problem})."
            )
        self.generators: list[torch.Generator] = []

    def __len__(self) -> int:
        """Minibatches per pass."""
        return self.samples_per_problem // self.minibatch_size

    def seed(self, seeds: Sequence[int]) -> None:
        """One generator per seed (``seeds`` flattened in seed order)."""
        self.generators = [torch.Generator().manual_seed(int(s)) for s in seeds]

    def __call__(self, flat: TensorDictBase, problems: torch.Size) -> Iterator[TensorDictBase]:
        n_problems = max(math.prod(problems), 1)
        if len(self.generators) != n_problems:
            raise ValueError(
                f"LossEpochs has {len(self.generators)} problem generators for {n_problems} problems: call "
                "seed_problems(seeds) first."
            )
        M = flat.shape[-1]
        order = torch.stack([torch.randperm(M, generator=g) for g in self.generators])  # [n_problems, M]
        rows = torch.arange(n_problems).unsqueeze(-1)
        shuffled = flat.reshape(n_problems, M)[rows, order]
        for start in range(0, M, self.minibatch_size):
            yield shuffled[:, start : start + self.minibatch_size].reshape(*problems, -1)
