"""Action sampling with one random stream per problem (docs/conventions.md §seeds)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModuleBase
from torch import nn

from torchrl_cmdp.streams import ProblemNoise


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


def _gaussian_base(dist: torch.distributions.Distribution) -> torch.distributions.Normal | None:
    """The ``Normal`` under ``dist`` — itself, an ``Independent`` over it, or a ``TransformedDistribution`` of either
    (TorchRL's ``TanhNormal``) — else ``None``."""
    if isinstance(dist, torch.distributions.TransformedDistribution):
        dist = dist.base_dist
    base = dist.base_dist if isinstance(dist, torch.distributions.Independent) else dist
    return base if type(base) is torch.distributions.Normal else None


def sample_per_problem(
    dist: torch.distributions.Distribution, generators: Sequence[torch.Generator], problem_dim: bool = True
) -> torch.Tensor | None:
    """``dist.sample()`` whose problem-``p`` draws come from ``generators[p]`` (``problem_dim``: ``p`` indexes the
    leading batch dim; else one generator for the whole batch), with the arithmetic on the whole batch at once;
    ``None`` for a family not listed here.

    * Gaussian (``Normal``, or ``Independent`` over it): ``torch.normal``'s own steps, ``ε ~ N(0, 1)`` per problem
      (one ``normal_`` of the problem's shape), then ``ε·σ + μ`` for the whole batch; a transformed Gaussian (TorchRL's
      ``TanhNormal``) the same, then its transforms;
    * ``Categorical``: ``multinomial(probs_p, 1, replacement=True)`` per problem, as ``Categorical.sample`` draws.

    The bits are those of ``dist_p.sample()`` from each problem's generator state, ``dist_p`` built on the
    problem's slice (``tests/modules/test_sampling.py``); docs/neural.md §speed. The generators are CPU ones: on
    another device the random numbers are drawn on the CPU and moved, so a seed draws the same on any device.
    """

    def per_problem(x: torch.Tensor) -> Sequence[torch.Tensor]:
        return x.unbind(0) if problem_dim else (x,)

    normal = _gaussian_base(dist)
    if normal is not None:
        noise = torch.empty(normal.loc.shape, dtype=normal.loc.dtype)  # drawn on the CPU generators, then moved
        for rows, g in zip(per_problem(noise), generators, strict=True):
            rows.normal_(generator=g)
        sample = noise.to(normal.loc.device).mul_(normal.scale).add_(normal.loc)
        for transform in getattr(dist, "transforms", ()):  # TanhNormal's squash onto the bounds
            sample = transform(sample)
        return sample
    if type(dist) is torch.distributions.Categorical:
        probs = dist.probs.cpu()
        actions = torch.empty(probs.shape[:-1], dtype=torch.long)
        for rows, out, g in zip(per_problem(probs), per_problem(actions), generators, strict=True):
            out.copy_(torch.multinomial(rows.reshape(-1, probs.shape[-1]), 1, True, generator=g).T.reshape(out.shape))
        return actions.to(dist.probs.device)
    return None


class PerProblemSampler(TensorDictModuleBase):
    """A stochastic actor whose actions are drawn problem by problem, each problem from its own random stream.

    ``actor``'s networks run once on the whole batch ``[*P, ...]`` (stacked per-seed networks); then problem ``p``
    draws its actions from its own generator state, which moves on, and ``action_log_prob`` is written. The draws
    are those ``actor``'s distribution on the problem's slice of the parameters makes, so a problem's actions are
    those a batch of one would draw, wherever it sits in a batch and whatever the other problems
    (docs/conventions.md §seeds). Gaussian and ``Categorical`` actors draw only the random numbers per problem
    (:func:`sample_per_problem`) and build one distribution for the batch; any other family builds one per
    problem and samples it from the global generator set to the problem's state. The losses keep using ``actor``
    (same parameters).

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

    def _generator(self, problem: int) -> torch.Generator:
        g = torch.Generator()
        g.set_state(self.rng_states[problem].clone())
        return g

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        params = self.actor.get_dist_params(tensordict)
        build = self.actor.module[-1]  # the probabilistic module: distribution from the parameters
        for key in build.in_keys:
            tensordict.set(key, params.get(key))
        dist = build.get_dist(params)
        generators = [self._generator(p) for p in range(self.rng_states.shape[0])]
        action = sample_per_problem(dist, generators, self.n_problems is not None)
        if action is not None:  # the family's draws, problem by problem; the arithmetic once for the batch
            for p, g in enumerate(generators):
                self.rng_states[p] = g.get_state()
            tensordict.set("action", action)
            tensordict.set(self.log_prob_key, dist.log_prob(action))
            return tensordict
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
        tensordict.set("action", stack(actions))
        tensordict.set(self.log_prob_key, stack(log_probs))
        return tensordict


class UniformWarmup(TensorDictModuleBase):
    """``policy``, or — while :attr:`warm` is set — actions uniform in the Bounded ``action_spec``, each problem from
    its own stream (:class:`ProblemNoise`), with their log-density ``−Σ log(high − low)``: an off-policy run's first
    ``init_random_frames`` (TorchRL's collector draws those from the global generator, so the seeds of a batch would
    share one stream; docs/off_policy.md §warm-up). :meth:`seed_problems` reseeds both.

    Args:
        policy: the per-problem sampler of the actor (its ``actor`` is what is saved and evaluated).
        action_spec: the env's Bounded action spec.
        n_problems: the number of problems.
    """

    def __init__(self, policy: PerProblemSampler, action_spec, n_problems: int) -> None:
        super().__init__()
        self.policy = policy
        self.in_keys, self.out_keys = list(policy.in_keys), list(policy.out_keys)
        low, high = action_spec.space.low, action_spec.space.high
        self.register_buffer("low", low.reshape(-1, low.shape[-1])[0].clone())
        self.register_buffer("high", high.reshape(-1, high.shape[-1])[0].clone())
        self.noise = ProblemNoise(n_problems)
        self.warm = True

    @property
    def actor(self):  # the trained actor (what the policy file and the evaluation read)
        return self.policy.actor

    @property
    def spec(self):
        return self.policy.spec

    def seed_problems(self, seeds: Sequence[int]) -> None:
        self.policy.seed_problems(seeds)
        self.noise.seed_problems([hash((int(s), 2)) % (2**31 - 1) for s in seeds])

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.policy(tensordict)  # every key the policy writes, so that the batches keep one layout
        if not self.warm:
            return tensordict
        width = self.high - self.low
        shape = (*tensordict.batch_size[1:], width.shape[-1])
        action = self.low + width * self.noise.uniform(shape, width.dtype)
        tensordict.set("action", action)
        log_prob = torch.full(action.shape[:-1], -float(width.log().sum()), dtype=width.dtype)
        tensordict.set(self.policy.log_prob_key, log_prob)
        return tensordict
