"""Action sampling with one random stream per problem (docs/conventions.md §seeds)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class PerProblemCategorical(nn.Module):
    """``action ~ Categorical(logits)`` where problem ``b`` (the leading dim) draws from its own generator.

    The draws of problem ``b`` are those ``torch.distributions.Categorical(logits=logits[b]).sample()`` makes
    from a global generator seeded with ``seeds[b]`` (one ``multinomial`` call with one sample per row), so a
    problem's actions do not depend on the rest of the batch or its position in it, and a batch of one gives
    the numbers a plain ``ProbabilisticActor`` gives after ``torch.manual_seed(seed)``.

    A problem whose logits are not finite samples uniformly instead and is flagged in :attr:`nonfinite` (the
    trainer marks it diverged; docs/conventions.md §divergence), so one problem's overflow cannot stop the batch.

    Args:
        seeds: one seed per problem.
    """

    def __init__(self, seeds: Sequence[int]) -> None:
        super().__init__()
        self.generators = [torch.Generator().manual_seed(int(s)) for s in seeds]
        self.register_buffer("nonfinite", torch.zeros(len(self.generators), dtype=torch.bool))

    def forward(self, logits: torch.Tensor) -> torch.Tensor:
        B, A = logits.shape[0], logits.shape[-1]
        if B != len(self.generators):
            raise ValueError(f"logits must lead with the {len(self.generators)} problems, got {list(logits.shape)}.")
        rows = logits.reshape(B, -1, A)
        return self.sample_counts(rows, torch.full((B,), rows.shape[1])).reshape(logits.shape[:-1])

    def sample_counts(self, logits: torch.Tensor, counts: torch.Tensor) -> torch.Tensor:
        """Draws for the first ``counts[b]`` rows of ``logits[b]`` (``[B, W, A]``; the rest are 0): a problem
        consumes its own stream by its own count, whatever the padding ``W`` of the batch."""
        normalized = logits - logits.logsumexp(-1, keepdim=True)  # as Categorical does, for identical draws
        probs = torch.softmax(normalized, -1)
        out = torch.zeros(logits.shape[:-1], dtype=torch.long)
        for b, g in enumerate(self.generators):
            n = int(counts[b])
            if n:
                rows = probs[b, :n]
                if not torch.isfinite(rows).all():
                    self.nonfinite[b] = True
                    rows = torch.full_like(rows, 1.0 / logits.shape[-1])
                out[b, :n] = torch.multinomial(rows, 1, True, generator=g).T.reshape(n)
        return out

    def get_extra_state(self) -> list[torch.Tensor]:
        return [g.get_state() for g in self.generators]

    def set_extra_state(self, state: list[torch.Tensor]) -> None:
        if len(state) != len(self.generators):
            raise ValueError(f"expected {len(self.generators)} generator states, got {len(state)}.")
        for g, value in zip(self.generators, state, strict=True):
            g.set_state(value)
