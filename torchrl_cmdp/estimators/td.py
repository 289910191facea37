"""Model-free estimation by tabular TD(0)/SARSA evaluation of the current policies (docs/reference.md §3)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.utils import NestedKey

from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.estimators.exact import TabularEstimator
from torchrl_cmdp.estimators.samplers import GenerativeSampler
from torchrl_cmdp.exact.evaluation import values_by_signal
from torchrl_cmdp.utils import as_hyperparameter, check_count


class TransitionSampler(Protocol):
    """Anything with ``sample(probs[B, S, A], n) -> TensorDict[B, n]`` in the layout of ``samplers.py``."""

    def sample(self, probs: torch.Tensor, n: int) -> TensorDict: ...


class TDEstimator(TabularEstimator):
    """TD(0)/SARSA evaluation of ``π_t`` for the reward and every constraint signal at once (docs/reference.md §3).

    Every call starts from ``Q̂ = 0`` and performs ``N = |S|·|A|·n`` updates, on samples ``(s, a, x, s', a')``
    with ``x ∈ {r, c_1, …, c_K}``::

        Q̂_x(s, a) += α · [x(s, a) + γ Q̂_x(s', a') − Q̂_x(s, a)]        (α = step_size, 0.01 in the reference code)

    then ``V̂ = Σ_a π_t Q̂``, ``Â = Q̂ − V̂`` (formed by the trainer) and ``Ĵ = ρᵀ V̂``. The samples are drawn ``chunk_size``
    transitions per batch entry at a time and each is used exactly once, in the order it was drawn, as in the
    reference code's stream.

    **Blocks.** The reference code applies the ``N`` updates one at a time in Python. Here they are applied
    ``block_size`` at a time per batch entry: the TD errors of a block are all computed from the ``Q̂`` before
    it, then added to ``Q̂`` in sample order. ``block_size = 1`` is the reference code's loop exactly. With ``b``
    updates per block a pair receives ``b/(|S||A|)`` of them on average, which change ``Q̂(s, a)`` by the sum of
    their TD errors instead of compounding them; the fixed point is unchanged and, while ``α·b/(|S||A|) ≪ 1``, so
    are the bias and the spread. The default ``b = 2|S||A|`` (200 on the gridworld: two updates per pair per
    block, ``α·b/(|S||A|) = 0.02``) moves the mean estimate by < 0.05 standard deviations and the spread by < 2%
    against one-at-a-time updates (``tests/estimators/test_td.py``, same random stream for both).

    **Speed.** The updates run in the compiled loops of :mod:`~torchrl_cmdp.estimators.kernels`; with the
    :class:`GenerativeSampler` its draws are decoded inside the same pass (the transitions are never
    materialised) and the batch entries are split among ``workers`` threads. An entry's updates
    are sequential whatever the thread count, so the numbers do not depend on it (docs/conventions.md,
    "Threads"). Any other :class:`TransitionSampler` goes through :meth:`TransitionSampler.sample` and the same
    update loop.

    Args:
        model: supplies ``|S|, |A|, γ, ρ`` only (the values come from the samples).
        sampler: a :class:`TransitionSampler` (``GenerativeSampler`` or ``CollectorSampler``).
        n_samples: ``n``, updates per state-action pair on average (the reference code: 1000, 2000, 3000).
        step_size: ``α`` in (0, 1].
        block_size: updates applied together per batch entry (≥ 1); ``None``: ``2·|S|·|A|``.
        chunk_size: transitions per batch entry drawn at a time (bounds memory).
        workers: threads the batch entries are split among with the generative sampler (``None``:
            ``torch.get_num_threads()``); the numbers do not depend on it.
    """

    @dataclass
    class _AcceptedKeys(TabularEstimator._AcceptedKeys):
        observation: NestedKey = "observation"
        action: NestedKey = "action"
        next_observation: NestedKey = ("next", "observation")
        next_action: NestedKey = ("next", "action")
        reward: NestedKey = ("next", "reward")
        cost: NestedKey = ("next", "cost")
        terminated: NestedKey = ("next", "terminated")

    is_exact = False

    def __init__(
        self,
        model: TabularCMDP,
        sampler: TransitionSampler,
        n_samples: int,
        step_size: float = 0.01,
        block_size: int | None = None,
        chunk_size: int = 50_000,
        workers: int | None = None,
    ) -> None:
        super().__init__()
        self.workers = None if workers is None else check_count(workers, "workers")
        if block_size is None:
            block_size = 2 * model.n_states * model.n_actions
        for name, value in (("n_samples", n_samples), ("block_size", block_size), ("chunk_size", chunk_size)):
            check_count(value, name)
        self.step_size = float(as_hyperparameter(step_size, "step_size (TD alpha)", high=1.0, high_inclusive=True))
        self.model = model
        self.sampler = sampler
        self.n_samples, self.block_size, self.chunk_size = int(n_samples), int(block_size), int(chunk_size)

    @property
    def resumable(self) -> bool:
        """Whether the sampler's random stream can be saved (the generative sampler's; the collector's cannot)."""
        return hasattr(self.sampler, "state_dict")

    def get_extra_state(self) -> dict | None:
        return self.sampler.state_dict() if self.resumable else None

    def set_extra_state(self, state: dict | None) -> None:
        if state is not None:
            self.sampler.load_state_dict(state)

    @property
    def n_updates(self) -> int:
        """``N = |S|·|A|·n`` per call."""
        return self.model.n_states * self.model.n_actions * self.n_samples

    def _chunks(self):
        """Sizes of the chunks one call draws per entry (blocks restart at each chunk)."""
        full, last = divmod(self.n_updates, self.chunk_size)
        return [self.chunk_size] * full + ([last] if last else [])

    def _generative_updates(self, q: np.ndarray, probs: torch.Tensor) -> None:
        """TD over the generative sampler's draws, decoded in the same compiled pass (never materialised).

        The entries are independent (own stream, own rows of ``Q̂``), so they are split among ``workers``
        threads; each entry's updates stay sequential, so the numbers do not depend on the thread count.
        """
        from torchrl_cmdp.estimators import kernels  # compiled by numba: imported where it runs (~0.6 s)

        S, A = self.model.n_states, self.model.n_actions
        sampler = self.sampler
        tables = (sampler.signals.numpy(), S, A, sampler.transitions.arrays, sampler.policy_table(probs).arrays)
        alpha = self.step_size

        def run(entries: range) -> None:
            for n in self._chunks():
                u = sampler.draw(n, entries).numpy()
                kernels.generative_td_blocks(
                    q, u, entries.start, *tables, self.block_size, alpha, alpha * self.model.gamma
                )

        B = probs.shape[0]
        workers = max(1, min(B, self.workers or torch.get_num_threads()))
        bounds = np.linspace(0, B, workers + 1).round().astype(int)
        groups = [range(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
        if workers == 1:
            run(groups[0])
            return
        with ThreadPoolExecutor(workers, thread_name_prefix="td") as pool:  # ≈ 0.1 ms a call, no state kept
            for future in [pool.submit(run, group) for group in groups]:
                future.result()

    def _sampled_updates(self, q: np.ndarray, probs: torch.Tensor) -> None:
        """TD over the transitions any :class:`TransitionSampler` returns, a chunk at a time."""
        from torchrl_cmdp.estimators import kernels

        keys, A, alpha = self.tensor_keys, self.model.n_actions, self.step_size
        for n in self._chunks():
            chunk = self.sampler.sample(probs, n)
            index = chunk.get(keys.observation) * A + chunk.get(keys.action)
            nxt = chunk.get(keys.next_observation) * A + chunk.get(keys.next_action)
            signal = torch.cat([chunk.get(keys.reward), chunk.get(keys.cost)], -1).to(torch.float64)
            alive = (~chunk.get(keys.terminated)).squeeze(-1).to(torch.float64)
            kernels.td_blocks(
                q, index.numpy(), nxt.numpy(), signal.contiguous().numpy(), alive.contiguous().numpy(),
                self.block_size, alpha, alpha * self.model.gamma,
            )  # fmt: skip

    @torch.no_grad()
    def estimate(self, probs: torch.Tensor) -> TensorDict:
        S, A, K = self.model.n_states, self.model.n_actions, self.model.n_constraints
        B = probs.shape[0]
        q = torch.zeros(B, S * A, 1 + K, dtype=torch.float64)
        if isinstance(self.sampler, GenerativeSampler):
            self._generative_updates(q.numpy(), probs)
        else:
            self._sampled_updates(q.numpy(), probs)
        q = q.reshape(B, S, A, 1 + K)
        v = torch.einsum("bsa,bsak->bsk", probs, q)
        j = torch.einsum("s,bsk->bk", self.model.rho.to(v), v)
        return values_by_signal(q, v, j, (B,))
