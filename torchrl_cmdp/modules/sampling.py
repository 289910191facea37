"""Action sampling with one random stream per problem (docs/conventions.md §seeds)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModuleBase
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


class PerProblemSampler(TensorDictModuleBase):
    """A stochastic actor whose actions are drawn problem by problem, each problem from its own random stream.

    ``actor``'s networks run once on the whole batch ``[*P, ...]`` (stacked per-seed networks); then, for each
    problem ``p``, its distribution (``actor``'s, on its slice of the parameters) draws ``action`` from the global
    generator set to the problem's own state and writes ``action_log_prob``, and the state moves on. A problem's
    actions are therefore those a batch of one would draw, wherever it sits in a batch and whatever the other
    problems (docs/conventions.md §seeds). The losses keep using ``actor`` (same parameters).

    The states are a buffer (``[n_problems, …]`` bytes): in ``state_dict``, picklable, loadable with
    ``weights_only=True``; :meth:`seed_problems` resets them.

    Args:
        actor: a ``ProbabilisticActor`` (its last module builds the distribution from the networks' outputs).
        n_problems: the number of problems (``None``: no problem dim, one stream for the whole batch).
        log_prob_key: where the log-probability of the action goes.
    """

    def __init__(
        self, actor: ProbabilisticTensorDictSequential, n_problems: int | None, log_prob_key: str = "action_log_prob"
    ) -> None:
        super().__init__()
        self.actor = actor
        self.n_problems = n_problems
        self.log_prob_key = log_prob_key
        self.in_keys = list(actor.in_keys)
        self.out_keys = list(dict.fromkeys([*actor.out_keys, "action", log_prob_key]))
        state = torch.Generator().get_state()
        self.register_buffer("rng_states", state.expand(n_problems or 1, state.numel()).clone())

    @property
    def spec(self):  # the actor's action spec (the trainer checks it against the env's)
        return getattr(self.actor, "spec", None)

    def seed_problems(self, seeds: Sequence[int]) -> None:
        """Reset problem ``p``'s stream to ``torch.manual_seed(seeds[p])``'s."""
        if len(seeds) != self.rng_states.shape[0]:
            raise ValueError(f"seed_problems needs {self.rng_states.shape[0]} seeds, got {len(seeds)}.")
        self.rng_states.copy_(torch.stack([torch.Generator().manual_seed(int(s)).get_state() for s in seeds]))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        params = self.actor.get_dist_params(tensordict)
        build = self.actor.module[-1]  # the probabilistic module: distribution from the parameters
        rows = [params] if self.n_problems is None else params.unbind(0)
        actions, log_probs = [], []
        with torch.random.fork_rng(devices=[]):
            for p, row in enumerate(rows):
                torch.set_rng_state(self.rng_states[p].clone())  # a view with an offset crashes set_rng_state
                dist = build.get_dist(row)
                action = dist.sample()
                actions.append(action)
                log_probs.append(dist.log_prob(action))
                self.rng_states[p] = torch.get_rng_state()
        stack = (lambda xs: xs[0]) if self.n_problems is None else (lambda xs: torch.stack(xs))
        for key in build.in_keys:
            tensordict.set(key, params.get(key))
        tensordict.set("action", stack(actions))
        tensordict.set(self.log_prob_key, stack(log_probs))
        return tensordict
