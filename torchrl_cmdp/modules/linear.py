"""Policies over hashed tile features, batched over independent problems (docs/reference.md §4, §5).

Both read ``tile_indices[*B, ..., A, n_tilings]`` (the active features of every action, see
:class:`~torchrl_cmdp.transforms.tile_coding.TileCoder`) and return logits ``[*B, ..., A]``; the leading dim
of the indices is the problem batch ``B`` (one parameter vector per problem).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.modules import ProbabilisticActor

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.modules.memo import FeatureRowMemo
from torchrl_cmdp.modules.policies import kt_policy
from torchrl_cmdp.modules.sampling import PerProblemCategorical
from torchrl_cmdp.modules.tensor_output import TensorOutputModule
from torchrl_cmdp.optim.coin_betting import kt_bet
from torchrl_cmdp.transforms.tile_coding import TileCoder
from torchrl_cmdp.utils import as_hyperparameter, expand_right


def gather_features(weights: torch.Tensor, tile_indices: torch.Tensor) -> torch.Tensor:
    """``Σ_j w[b, idx_j, ...]`` over the active features: ``weights[B, d, *E]``, indices ``[B, ..., T]``."""
    B, d = weights.shape[:2]
    extra = weights.shape[2:]
    rows = (tile_indices.reshape(B, -1) + torch.arange(B, device=weights.device).view(B, 1) * d).reshape(-1)
    picked = weights.reshape(B * d, *extra).index_select(0, rows)  # one contiguous row per active feature
    return picked.reshape(*tile_indices.shape, *extra).sum(tile_indices.ndim - 1)


class LinearSoftmaxPolicy(nn.Module):
    """``π_θ(a|s) = softmax_a θᵀφ(s, a)`` with binary tile features, ``θ[B, d]`` (sMDPO, docs/reference.md §5.1)."""

    def __init__(self, weights: torch.Tensor) -> None:
        super().__init__()
        self.weights = nn.Parameter(weights.detach().clone())

    @classmethod
    def normal(
        cls, seeds: list[int], n_features: int, std: float = 1.0, dtype: torch.dtype = torch.float64
    ) -> LinearSoftmaxPolicy:
        """``θ₀ ~ N(0, std²)^d`` per problem, drawn from a generator seeded with its run seed (docs/reference.md §5.1,
        §7).

        ``std = 1`` is the reference code's initialisation; ``std = 0`` gives ``θ₀ = 0``, the uniform policy.
        """
        std = float(as_hyperparameter(std, "init_std", low=0.0, low_inclusive=True))
        gens = [torch.Generator().manual_seed(int(s)) for s in seeds]
        rows = [std * torch.randn(n_features, generator=g, dtype=dtype) for g in gens]
        return cls(torch.stack(rows))

    def forward(self, tile_indices: torch.Tensor) -> torch.Tensor:
        return gather_features(self.weights, tile_indices)


class ReplayedPolicy(nn.Module):
    """A policy defined by its history of LSTDQ weights and multipliers, replayed at query time.

    ``π_0`` is uniform; with ``Q_{L,k}(s, ·) = φ(s, ·)ᵀ W_k (1, σλ_k)`` the recursion for ``k = 0 … t−1`` is, at
    every state, the step the tabular forms take through their loss and optimiser (docs/algorithms.md §GDA, §CBP):

    * ``rule="npg"`` (GDA, docs/reference.md §5.2): ``π_{k+1} ∝ π_k exp(α [Q_{L,k} − τ max(log π_k, −25)])``, the
      SGD step of size 1 on the linear surrogate ``−Σ α (Q_L − τ max(log π, −25)) · log π``
      (:func:`npg_step`);
    * ``rule="kt"`` (CBP, docs/reference.md §5.3): the :class:`~torchrl_cmdp.optim.KT` optimiser's bet
      (:func:`~torchrl_cmdp.optim.coin_betting.kt_bet`) on the centred outcomes of ``g = (Q_{L,k} − τ max(log π_k,
      −25)) / G_max``, the policy :func:`~torchrl_cmdp.modules.policies.kt_policy` of the bets.

    Why a replay rather than one parameter vector: the policy at a state is a function of every past ``Q_{L,k}``
    there — KT's bets are not linear in the features, and NPG's clip of ``log π`` at −25 breaks its linearity — so
    the history is the policy's parameter.

    The policy at a state depends only on its active features, so the recursion state of every distinct
    feature row met so far is kept in a :class:`~torchrl_cmdp.modules.memo.FeatureRowMemo` and advanced by one
    step in :meth:`append_`; only rows never seen before are replayed from ``k = 0``. The outputs are the
    replay's (the memo is exact; ``memo_capacity=0`` replays every query).

    Args:
        batch: number of problems ``B``.
        n_features: ``d``.
        n_actions: ``A``.
        constraints: gives the Lagrangian mix of the weight columns.
        rule: ``"npg"`` or ``"kt"``.
        lr: GDA's ``α_π`` (float or ``[B]``); unused by ``"kt"``.
        gradient_bound: CBP's ``G_max``; unused by ``"npg"``.
        entropy: ``τ`` (the reference code: 5e-3).
        memo_capacity: the most feature rows memoised (0: none).
    """

    def __init__(
        self,
        batch: int,
        n_features: int,
        n_actions: int,
        constraints: ConstraintSet,
        rule: str,
        lr: float | torch.Tensor = 1.0,
        gradient_bound: float = 1.0,
        entropy: float = 5e-3,
        memo_capacity: int = 1_000_000,
    ) -> None:
        super().__init__()
        if rule not in ("npg", "kt"):
            raise ValueError(f"rule must be 'npg' or 'kt', got {rule!r}.")
        self.rule, self.n_actions, self.constraints = rule, n_actions, constraints
        self.entropy = float(as_hyperparameter(entropy, "entropy (tau)", low=0.0, low_inclusive=True))
        self.register_buffer("lr", as_hyperparameter(lr, "actor_optimizer.lr (alpha_pi)").expand(batch).clone())
        self.gradient_bound = float(as_hyperparameter(gradient_bound, "gradient_bound (G_max)"))
        self.register_buffer("mixed_weights", torch.zeros(batch, n_features, 0, dtype=torch.float64))
        self._uniform = torch.full((n_actions,), 1.0 / n_actions, dtype=torch.float64)  # π_0, broadcast per row
        self.memo_capacity = memo_capacity
        self._memo: FeatureRowMemo | None = None
        self._memo_steps = 0

    @property
    def n_steps(self) -> int:
        return self.mixed_weights.shape[-1]

    @torch.no_grad()
    def append_(self, weights: torch.Tensor, multipliers: torch.Tensor) -> None:
        """Add ``(W_t[B, d, 1+K], λ_t[B, K])``: the policy becomes ``π_{t+1}``."""
        mixed = self.constraints.lagrangian(weights[..., 0], weights[..., 1:], multipliers)  # [B, d]
        self.mixed_weights = torch.cat([self.mixed_weights, mixed.unsqueeze(-1)], -1)
        if self._memo is not None and self._memo_steps == self.n_steps - 1:
            t = self.n_steps
            self._memo.map_(lambda problem, rows, state: self._step(state, self._q(problem, rows, t - 1), t, problem))
            self._memo_steps = t

    def _load_from_state_dict(self, state_dict: dict, prefix: str, *args: Any, **kwargs: Any) -> None:
        history = state_dict.get(prefix + "mixed_weights")
        if history is not None:  # the history's length is part of the state: take the saved one's shape
            self.mixed_weights = torch.empty_like(history)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._memo = None  # a new history: the memoised states no longer apply

    # ------------------------------------------------------------------------------------------ the recursion
    def _q(self, problem: torch.Tensor, rows: torch.Tensor, steps: int | slice) -> torch.Tensor:
        """``Q_{L,k}`` of flat rows: ``problem[M]``, ``rows[M, A·T]`` → ``[M, A]`` (``[M, A, k]`` for a slice)."""
        B, d, _ = self.mixed_weights.shape
        columns = self.mixed_weights[..., steps].reshape(B * d, -1)
        picked = columns.index_select(0, (rows + problem.unsqueeze(-1) * d).reshape(-1))
        q = picked.reshape(rows.shape[0], self.n_actions, -1, picked.shape[-1]).sum(2)
        return q if isinstance(steps, slice) else q.squeeze(-1)

    def _initial_state(self, n: int) -> tuple[torch.Tensor, ...]:
        log_uniform = torch.full((n, self.n_actions), -math.log(self.n_actions), dtype=torch.float64)
        if self.rule == "npg":
            return (log_uniform,)
        probs = log_uniform.exp()
        return torch.zeros_like(probs), torch.ones_like(probs), torch.ones_like(probs), probs

    def _step(
        self, state: tuple[torch.Tensor, ...], q: torch.Tensor, step: int, problem: torch.Tensor
    ) -> tuple[torch.Tensor, ...]:
        """One step ``k → k + 1`` (``step = k + 1``) of the recursion for rows of ``problem`` given ``Q_{L,k}``."""
        if self.rule == "npg":
            return (npg_step(state[0], q, self.lr[problem], self.entropy),)
        sum_grad, wealth, bet, probs = state
        probs = probs.clamp_min(1e-11)
        grad = (q - self.entropy * probs.log().clamp_min(-25.0)) / self.gradient_bound
        outcome = grad - (grad * probs).sum(-1, keepdim=True)  # the centred coin outcomes g̃ (actions as experts)
        bet, sum_grad, wealth = kt_bet(bet, outcome, sum_grad, wealth, step)  # the KT optimiser's bet
        return sum_grad, wealth, bet, kt_policy(self._uniform, bet)

    def _replay(self, problem: torch.Tensor, rows: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The recursion state after all ``t`` steps, from ``π_0`` (NPG in closed form where no clip binds)."""
        q_hist = self._q(problem, rows, slice(None))  # [M, A, t]
        state = self._initial_state(rows.shape[0])
        if self.rule == "npg":
            return (self._replay_npg(state[0], q_hist, problem),)
        for k in range(self.n_steps):
            state = self._step(state, q_hist[..., k], k + 1, problem)
        return state

    def _decay_weights(self, t: int) -> torch.Tensor:
        """``W[b, k, j] = α_b (1 − α_b τ)^{k−j}`` for ``j ≤ k`` (cached: it only changes when the history grows)."""
        cached = getattr(self, "_decay_cache", None)
        if cached is not None and cached[0] == t and torch.equal(cached[1], self.lr):
            return cached[2]
        lr = self.lr
        k = torch.arange(t, dtype=lr.dtype)
        gap = (k.view(-1, 1) - k.view(1, -1)).clamp_min(0)  # k − j
        weights = lr.view(-1, 1, 1) * torch.tril((1.0 - lr * self.entropy).view(-1, 1, 1) ** gap)
        self._decay_cache = (t, lr.clone(), weights)
        return weights

    def _replay_npg(self, log_probs: torch.Tensor, q_hist: torch.Tensor, problem: torch.Tensor) -> torch.Tensor:
        """The NPG recursion, in closed form where it is linear, step by step where the clips bind.

        While every ``log π_k ≥ −25`` neither clip acts and, up to a per-state constant that softmax ignores,
        ``l_{k+1} = (1 − ατ) l_k + α Q_{L,k}``: all the intermediate logits are one matrix product with the
        decay weights ``α (1 − ατ)^{k−j}``. Rows where some intermediate ``log π_k`` falls below −25 are
        replayed with :func:`npg_step` exactly as the reference code does.
        """
        M, A, t = q_hist.shape
        weights = self._decay_weights(t)
        logits = torch.empty_like(q_hist)
        for b in problem.unique().tolist():
            rows = (problem == b).nonzero().squeeze(-1)
            logits[rows] = (q_hist[rows].reshape(-1, t) @ weights[b].T).reshape(-1, A, t)
        logits = logits + log_probs.unsqueeze(-1)  # after step k
        intermediate = logits - torch.logsumexp(logits, -2, keepdim=True)  # log π_{k+1}
        out = intermediate[..., -1]
        binding = (intermediate[..., :-1] < -25.0).flatten(-2).any(-1)  # [M]: a clip would act
        if binding.any():
            rows = binding.nonzero().squeeze(-1)
            exact = log_probs[rows]
            for k in range(t):
                (exact,) = self._step((exact,), q_hist[rows, :, k], k + 1, problem[rows])
            out = out.index_put((rows,), exact)
        return out

    def _log_probs(self, state: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return state[0] if self.rule == "npg" else state[-1].log()

    # ------------------------------------------------------------------------------------------------ query
    def forward(self, tile_indices: torch.Tensor) -> torch.Tensor:
        """``tile_indices[B, ..., A, T]`` → ``log π_t(·|s)`` ``[B, ..., A]``."""
        *lead, A, T = tile_indices.shape
        rows = tile_indices.reshape(-1, A * T)
        if self.n_steps == 0:
            return self._log_probs(self._initial_state(rows.shape[0])).reshape(*lead, A)
        B = self.mixed_weights.shape[0]
        if lead[0] != B:
            raise ValueError(
                f"tile_indices must lead with the problem batch {B}, got shape {list(tile_indices.shape)}."
            )
        problem = torch.arange(B).repeat_interleave(rows.shape[0] // B)
        if self._memo is None or self._memo_steps != self.n_steps:
            self._memo, self._memo_steps = FeatureRowMemo(A * T, self.memo_capacity), self.n_steps
        slots = self._memo.lookup(problem, rows)
        miss = slots < 0
        if not miss.any():
            return self._log_probs(self._memo.gather(slots)).reshape(*lead, A)
        out = torch.empty(rows.shape[0], A, dtype=torch.float64)
        hit = ~miss
        if hit.any():
            out[hit] = self._log_probs(self._memo.gather(slots[hit]))
        keyed, inverse = torch.unique(torch.cat([problem[miss, None], rows[miss]], -1), dim=0, return_inverse=True)
        state = self._replay(keyed[:, 0], keyed[:, 1:])
        self._memo.insert(keyed[:, 0], keyed[:, 1:], state)
        out[miss] = self._log_probs(state)[inverse]
        return out.reshape(*lead, A)


def make_linear_actor(
    policy: nn.Module,
    coder: TileCoder,
    observation_key: str = "observation",
    return_log_prob: bool = True,
    seeds: Sequence[int] | None = None,
) -> TensorDictSequential:
    """``observation → tile_indices → logits → action``: a TorchRL ``ProbabilisticActor`` (Categorical) or, with
    ``seeds``, the same with one random stream per problem (:class:`~.sampling.PerProblemCategorical`)."""
    module = TensorDictSequential(
        TensorOutputModule(coder, in_keys=[observation_key], out_keys=["tile_indices"]),
        TensorOutputModule(policy, in_keys=["tile_indices"], out_keys=["logits"]),
    )
    if seeds is not None:
        sampler = TensorOutputModule(PerProblemCategorical(seeds), in_keys=["logits"], out_keys=["action"])
        return TensorDictSequential(module, sampler)
    return ProbabilisticActor(
        module,
        in_keys=["logits"],
        out_keys=["action"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=return_log_prob,
    )


def make_feature_actor(policy: LinearSoftmaxPolicy) -> ProbabilisticActor:
    """``π`` over precomputed ``tile_indices`` (sMDPO's surrogate reuses one batch of samples, docs/reference.md
    §5.1): ``tile_indices → logits → Categorical``."""
    module = TensorOutputModule(policy, in_keys=["tile_indices"], out_keys=["logits"])
    return ProbabilisticActor(module, in_keys=["logits"], distribution_class=torch.distributions.Categorical)


def npg_step(log_probs: torch.Tensor, q_value: torch.Tensor, lr: torch.Tensor, entropy: float = 0.0) -> torch.Tensor:
    """``π' ∝ π · exp(α [Q_L − τ·max(log π, −25)])`` with π clipped at 1e-11 first (docs/reference.md §5.2), in log
    space: one SGD step of size 1 on the linear surrogate ``−Σ α (Q_L − τ max(log π, −25)) · l`` of the (clipped)
    log-probabilities ``l``, then renormalised (docs/algorithms.md §GDA). ``lr`` broadcasts from the left."""
    lr = expand_right(lr.to(q_value), q_value.ndim)
    if entropy:
        log_probs = log_probs.clamp_min(torch.log(torch.tensor(1e-11, dtype=log_probs.dtype)))
        q_value = q_value - entropy * log_probs.clamp_min(-25.0)
    logits = log_probs + lr * q_value
    return logits - torch.logsumexp(logits, -1, keepdim=True)
