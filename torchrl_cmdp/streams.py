"""Random streams with one generator per problem (seed), reseeded per iteration (docs/conventions.md §seeds)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn


class ProblemNoise(nn.Module):
    """Standard-normal noise and integer draws with one random stream per problem (the leading dim), reseeded with
    :meth:`seed_problems`: an off-policy update's reparameterised actions and replay indices (docs/conventions.md
    §seeds). The streams are a buffer, so ``state_dict`` resumes them."""

    def __init__(self, n_problems: int) -> None:
        super().__init__()
        state = torch.Generator().get_state()
        self.register_buffer("rng_states", state.expand(n_problems, state.numel()).clone())

    def seed_problems(self, seeds: Sequence[int]) -> None:
        """Reset problem ``p``'s stream to ``torch.Generator().manual_seed(seeds[p])``'s."""
        if len(seeds) != self.rng_states.shape[0]:
            raise ValueError(f"seed_problems needs {self.rng_states.shape[0]} seeds, got {len(seeds)}.")
        self.rng_states.copy_(torch.stack([torch.Generator().manual_seed(int(s)).get_state() for s in seeds]))

    def _draw(self, fill: Callable[[torch.Generator], torch.Tensor]) -> list[torch.Tensor]:
        rows = []
        for p in range(self.rng_states.shape[0]):
            g = torch.Generator()
            g.set_state(self.rng_states[p].clone())
            rows.append(fill(g))
            self.rng_states[p] = g.get_state()
        return rows

    def normal(self, shape: Sequence[int], dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """``ε [P, *shape] ~ N(0, 1)``, row ``p`` from problem ``p``'s stream."""
        return torch.stack(self._draw(lambda g: torch.empty(tuple(shape), dtype=dtype).normal_(generator=g)))

    def uniform(self, shape: Sequence[int], dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """``[P, *shape]`` uniform in ``[0, 1)``, row ``p`` from problem ``p``'s stream."""
        return torch.stack(self._draw(lambda g: torch.rand(tuple(shape), dtype=dtype, generator=g)))

    def randint(self, high: int, shape: Sequence[int]) -> torch.Tensor:
        """``[P, *shape]`` uniform integers in ``[0, high)``, row ``p`` from problem ``p``'s stream."""
        return torch.stack(self._draw(lambda g: torch.randint(high, tuple(shape), generator=g)))
