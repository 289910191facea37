"""Policies over hashed tile features, batched over independent problems (SPEC §4, §5).

Both read ``tile_indices[*B, ..., A, n_tilings]`` (the active features of every action, see
:class:`~torchrl_cmdp.transforms.tile_coding.TileCoder`) and return logits ``[*B, ..., A]``; the leading dim
of the indices is the problem batch ``B`` (one parameter vector per problem).
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import ProbabilisticActor

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.modules.policy_steps import kt_step, npg_step
from torchrl_cmdp.transforms.tile_coding import TileCoder
from torchrl_cmdp.utils import as_hyperparameter


def gather_features(weights: torch.Tensor, tile_indices: torch.Tensor) -> torch.Tensor:
    """``Σ_j w[b, idx_j, ...]`` over the active features: ``weights[B, d, *E]``, indices ``[B, ..., T]``."""
    B, d = weights.shape[:2]
    extra = weights.shape[2:]
    rows = (tile_indices.reshape(B, -1) + torch.arange(B, device=weights.device).view(B, 1) * d).reshape(-1)
    picked = weights.reshape(B * d, *extra).index_select(0, rows)  # one contiguous row per active feature
    return picked.reshape(*tile_indices.shape, *extra).sum(tile_indices.ndim - 1)


class LinearSoftmaxPolicy(nn.Module):
    """``π_θ(a|s) = softmax_a θᵀφ(s, a)`` with binary tile features, ``θ[B, d]`` (sMDPO, SPEC §5.1)."""

    def __init__(self, weights: torch.Tensor) -> None:
        super().__init__()
        self.weights = nn.Parameter(weights.detach().clone())

    @classmethod
    def normal(cls, seeds: list[int], n_features: int, dtype: torch.dtype = torch.float64) -> LinearSoftmaxPolicy:
        """``θ₀ ~ N(0, 1)^d`` per problem, drawn from a generator seeded with its run seed (SPEC §5.1, §7)."""
        rows = [torch.randn(n_features, generator=torch.Generator().manual_seed(int(s)), dtype=dtype) for s in seeds]
        return cls(torch.stack(rows))

    def forward(self, tile_indices: torch.Tensor) -> torch.Tensor:
        return gather_features(self.weights, tile_indices)


class ReplayedPolicy(nn.Module):
    """A policy defined by its history of LSTDQ weights and multipliers, replayed at query time.

    ``π_0`` is uniform; with ``Q_{L,k}(s, ·) = φ(s, ·)ᵀ W_k (1, σλ_k)`` the recursion for ``k = 0 … t−1`` is

    * ``rule="npg"`` (GDA, SPEC §5.2): ``π_{k+1} ∝ π_k exp(α [Q_{L,k} − τ max(log π_k, −25)])``;
    * ``rule="kt"`` (CBP, SPEC §5.3): the KT coin-betting step on ``g = (Q_{L,k} − τ max(log π_k, −25)) / G_max``.

    Args:
        batch: number of problems ``B``.
        n_features: ``d``.
        n_actions: ``A``.
        constraints: gives the Lagrangian mix of the weight columns.
        rule: ``"npg"`` or ``"kt"``.
        lr: GDA's ``α_π`` (float or ``[B]``); unused by ``"kt"``.
        gradient_bound: CBP's ``G_max``; unused by ``"npg"``.
        entropy: ``τ`` (the seed: 5e-3).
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
    ) -> None:
        super().__init__()
        if rule not in ("npg", "kt"):
            raise ValueError(f"rule must be 'npg' or 'kt', got {rule!r}.")
        self.rule, self.n_actions, self.constraints = rule, n_actions, constraints
        self.entropy = float(as_hyperparameter(entropy, "entropy (tau)", low=0.0, low_inclusive=True))
        self.register_buffer("lr", as_hyperparameter(lr, "policy_lr (alpha_pi)"))
        self.gradient_bound = float(as_hyperparameter(gradient_bound, "gradient_bound (G_max)"))
        self.register_buffer("mixed_weights", torch.zeros(batch, n_features, 0, dtype=torch.float64))

    @property
    def n_steps(self) -> int:
        return self.mixed_weights.shape[-1]

    @torch.no_grad()
    def append_(self, weights: torch.Tensor, multipliers: torch.Tensor) -> None:
        """Add ``(W_t[B, d, 1+K], λ_t[B, K])``: the policy becomes ``π_{t+1}``."""
        mixed = self.constraints.lagrangian(weights[..., 0], weights[..., 1:], multipliers)  # [B, d]
        self.mixed_weights = torch.cat([self.mixed_weights, mixed.unsqueeze(-1)], -1)

    def forward(self, tile_indices: torch.Tensor) -> torch.Tensor:
        shape = (*tile_indices.shape[:-2], self.n_actions)
        log_probs = torch.full(shape, -torch.log(torch.tensor(float(self.n_actions))).item(), dtype=torch.float64)
        if self.n_steps == 0:
            return log_probs
        q_hist = gather_features(self.mixed_weights, tile_indices)  # [B, ..., A, t]
        if self.rule == "npg":
            return self._replay_npg(log_probs, q_hist)
        initial = log_probs.exp()
        sum_grad, wealth, bet = torch.zeros_like(initial), torch.ones_like(initial), torch.ones_like(initial)
        probs = initial
        for k in range(self.n_steps):
            probs = probs.clamp_min(1e-11)
            q = q_hist[..., k] - self.entropy * probs.log().clamp_min(-25.0)
            sum_grad, wealth, bet, probs = kt_step(
                sum_grad, wealth, bet, q / self.gradient_bound, probs, k + 1, initial
            )
        return probs.log()

    def _decay_weights(self, lr: torch.Tensor, t: int) -> torch.Tensor:
        """``W[b, k, j] = α_b (1 − α_b τ)^{k−j}`` for ``j ≤ k`` (cached: it only changes when the history grows)."""
        cached = getattr(self, "_decay_cache", None)
        if cached is not None and cached[0] == t and torch.equal(cached[1], lr):
            return cached[2]
        k = torch.arange(t, dtype=lr.dtype)
        gap = (k.view(-1, 1) - k.view(1, -1)).clamp_min(0)  # k − j
        weights = lr.view(-1, 1, 1) * torch.tril((1.0 - lr * self.entropy).view(-1, 1, 1) ** gap)
        self._decay_cache = (t, lr.clone(), weights)
        return weights

    def _replay_npg(self, log_probs: torch.Tensor, q_hist: torch.Tensor) -> torch.Tensor:
        """The NPG recursion, in closed form where it is linear, step by step where the clips bind.

        While every ``log π_k ≥ −25`` neither clip acts and, up to a per-state constant that softmax ignores,
        ``l_{k+1} = (1 − ατ) l_k + α Q_{L,k}``: all the intermediate logits are one matrix product with the
        decay weights ``α (1 − ατ)^{k−j}``. Rows where some intermediate ``log π_k`` falls below −25 are
        replayed with :func:`npg_step` exactly as the seed does.
        """
        B, t = q_hist.shape[0], q_hist.shape[-1]
        lr = self.lr.to(q_hist).expand(B)
        weights = self._decay_weights(lr, t)
        flat = q_hist.reshape(B, -1, t)
        logits = (flat @ weights.transpose(1, 2)).reshape(q_hist.shape) + log_probs.unsqueeze(-1)  # after step k
        intermediate = logits - torch.logsumexp(logits, -2, keepdim=True)  # log π_{k+1}
        binding = (intermediate[..., :-1] < -25.0).flatten(-2).any(-1)  # [B, ...]: a clip would act
        out = intermediate[..., -1]
        if binding.any():
            rows = binding.nonzero(as_tuple=True)
            exact, q_rows, lr_rows = log_probs[rows], q_hist[rows], lr[rows[0]]
            for step in range(t):
                exact = npg_step(exact, q_rows[..., step], lr_rows, self.entropy)
            out = out.index_put(rows, exact)
        return out


def make_linear_actor(
    policy: nn.Module, coder: TileCoder, observation_key: str = "observation", return_log_prob: bool = True
) -> ProbabilisticActor:
    """``observation → tile_indices → logits → action`` as a TorchRL ``ProbabilisticActor`` (Categorical)."""
    module = TensorDictSequential(
        TensorDictModule(coder, in_keys=[observation_key], out_keys=["tile_indices"]),
        TensorDictModule(policy, in_keys=["tile_indices"], out_keys=["logits"]),
    )
    return ProbabilisticActor(
        module,
        in_keys=["logits"],
        out_keys=["action"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=return_log_prob,
    )
