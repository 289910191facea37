"""Model-free estimation by tabular TD(0)/SARSA evaluation of the current policies (docs/reference.md §3)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch
from tensordict import TensorDict
from tensordict.utils import NestedKey

from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.estimators.exact import TabularEstimator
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
    transitions per batch entry at a time and consumed time-major in the order they were drawn, so every sample
    is used exactly once, as in the reference code's stream (each sample is used once, so a replay buffer would
    only copy them: measured ≈ 20 % of a call).

    **Blocks.** The reference code applies the ``N`` updates one at a time in Python. Here they are applied
    ``block_size`` at a time per batch entry: the TD errors of a block are all computed from the ``Q̂`` before
    it and summed into ``Q̂`` (``index_add``). ``block_size = 1`` is the reference code's loop exactly. With ``b``
    updates
    per block a pair receives ``b/(|S||A|)`` of them on average, which change ``Q̂(s, a)`` by the sum of their
    TD errors instead of compounding them; the fixed point is unchanged and, while ``α·b/(|S||A|) ≪ 1``, so are
    the bias and the spread. The default ``b = 2|S||A|`` (200 on the gridworld: two updates per pair per block,
    ``α·b/(|S||A|) = 0.02``) moves the mean estimate by < 0.05 standard deviations and the spread by < 2%
    against one-at-a-time updates (``tests/test_td.py``, same random stream for both).

    Args:
        model: supplies ``|S|, |A|, γ, ρ`` only (the values come from the samples).
        sampler: a :class:`TransitionSampler` (``GenerativeSampler`` or ``CollectorSampler``).
        n_samples: ``n``, updates per state-action pair on average (the reference code: 1000, 2000, 3000).
        step_size: ``α`` in (0, 1].
        block_size: updates applied together per batch entry (≥ 1); ``None``: ``2·|S|·|A|``.
        chunk_size: transitions per batch entry drawn at a time (bounds memory).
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
    ) -> None:
        super().__init__()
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

    @torch.no_grad()
    def forward(self, probs: torch.Tensor) -> TensorDict:
        S, A, K = self.model.n_states, self.model.n_actions, self.model.n_constraints
        B = probs.shape[0]
        q = torch.zeros(B * S * A, 1 + K, dtype=torch.float64)
        offset = torch.arange(B).unsqueeze(0) * (S * A)  # [1, B]
        keys, gamma, alpha = self.tensor_keys, self.model.gamma, self.step_size
        remaining = self.n_updates
        while remaining > 0:
            n = min(self.chunk_size, remaining)
            remaining -= n
            chunk = self.sampler.sample(probs, n).transpose(0, 1)  # [n, B], time-major: consumed in sampling order
            # flat, time-major: block k is the contiguous range [k·b·B, (k+1)·b·B)
            index = (chunk.get(keys.observation) * A + chunk.get(keys.action) + offset).reshape(-1)
            nxt = (chunk.get(keys.next_observation) * A + chunk.get(keys.next_action) + offset).reshape(-1)
            signal = alpha * torch.cat([chunk.get(keys.reward), chunk.get(keys.cost)], -1).reshape(-1, 1 + K)
            bootstrap = (alpha * gamma) * (~chunk.get(keys.terminated)).reshape(-1, 1).to(q.dtype)
            step = self.block_size * B
            for start in range(0, n * B, step):
                i, j = index[start : start + step], nxt[start : start + step]
                # α·δ = α·x + α·γ·Q̂(s', a') − α·Q̂(s, a)
                update = torch.addcmul(signal[start : start + step], bootstrap[start : start + step], q[j])
                q.index_add_(0, i, update.sub_(q[i], alpha=alpha))
        q = q.reshape(B, S, A, 1 + K)
        v = torch.einsum("bsa,bsak->bsk", probs, q)
        j = torch.einsum("s,bsk->bk", self.model.rho.to(v), v)
        return self._rename(
            TensorDict(
                q_reward=q[..., 0],
                q_cost=q[..., 1:],
                v_reward=v[..., 0],
                v_cost=v[..., 1:],
                j_reward=j[..., 0],
                j_cost=j[..., 1:],
                batch_size=[B],
            )
        )
