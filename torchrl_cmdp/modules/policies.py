"""Tabular softmax policies, batched over independent problems (seeds × configurations)."""

from __future__ import annotations

import torch
from torch import nn
from torchrl.modules import ProbabilisticActor

from torchrl_cmdp.modules.tensor_output import TensorOutputModule


def tabular_softmax(logits: torch.Tensor) -> torch.Tensor:
    """``softmax`` over the (small) last dim, computed along a strided view.

    Same values as ``torch.softmax(logits, -1)``; torch's kernel is ~6× slower when the reduced dim is
    the innermost one of size 4, which dominates the tabular inner loops.
    """
    return torch.softmax(logits.transpose(-1, -2), -2).transpose(-1, -2).contiguous()


def kt_policy(initial_probs: torch.Tensor, bet: torch.Tensor) -> torch.Tensor:
    """The policy of KT bets with actions as experts (Orabona & Pál 2016, Alg. 2; docs/algorithms.md §CBP):
    ``π = π₁ max(0, w) / ‖·‖₁`` over the actions (``π₁`` where the norm is 0)."""
    p_hat = initial_probs * bet.clamp_min(0.0)
    norm = p_hat.sum(-1, keepdim=True)
    return torch.where(norm > 0, p_hat / norm.clamp_min(torch.finfo(p_hat.dtype).tiny), initial_probs)


class TabularSoftmaxPolicy(nn.Module):
    """``π_θ(a|s) = softmax_a θ[*B, s, a]`` for a batch ``B`` of independent tabular policies.

    ``forward(observation)`` maps state indices ``[*B, *E]`` to logits ``[*B, *E, A]``, so it plugs into a
    :class:`~tensordict.nn.TensorDictModule` (see :func:`make_tabular_actor`).
    """

    def __init__(self, logits: torch.Tensor) -> None:
        super().__init__()
        if logits.ndim < 2:
            raise ValueError(f"logits must have shape [*B, S, A], got {tuple(logits.shape)}.")
        self.logits = nn.Parameter(logits.detach().clone())

    @classmethod
    def uniform(
        cls, batch_shape: tuple[int, ...], n_states: int, n_actions: int, dtype: torch.dtype = torch.float64
    ) -> TabularSoftmaxPolicy:
        """``θ₀ = 0``: the uniform policy (sMDPO's initial policy, docs/reference.md §5.1)."""
        return cls(torch.zeros(*batch_shape, n_states, n_actions, dtype=dtype))

    @classmethod
    def from_probs(cls, probs: torch.Tensor) -> TabularSoftmaxPolicy:
        """The softmax policy with ``θ = log π`` (``−inf`` where ``π = 0``)."""
        return cls(probs.log())

    @property
    def batch_shape(self) -> torch.Size:
        return self.logits.shape[:-2]

    def probs(self) -> torch.Tensor:
        """``π[*B, S, A]``."""
        return tabular_softmax(self.logits.detach())

    @torch.no_grad()
    def set_probs_(self, probs: torch.Tensor) -> None:
        """Set ``θ = log π`` in place."""
        self.logits.copy_(probs.log())

    @torch.no_grad()
    def recenter_(self) -> None:
        """Subtract each state's max logit; ``π`` is unchanged and the logits stay bounded."""
        self.logits.sub_(self.logits.amax(-1, keepdim=True))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        batch = self.batch_shape
        if observation.shape[: len(batch)] != batch:
            raise ValueError(
                f"observation must start with the policy batch shape {tuple(batch)}, got {tuple(observation.shape)}."
            )
        n = batch.numel()
        S, A = self.logits.shape[-2:]
        table = self.logits.reshape(n, S, A)
        index = observation.reshape(n, -1).long()
        out = table.gather(1, index.unsqueeze(-1).expand(n, index.shape[1], A))
        return out.reshape(*observation.shape, A)


def make_tabular_actor(
    policy: TabularSoftmaxPolicy,
    observation_key: str = "observation",
    action_key: str = "action",
    return_log_prob: bool = True,
) -> ProbabilisticActor:
    """Wrap a tabular policy as a TorchRL ``ProbabilisticActor`` with a ``Categorical`` distribution.

    It reads ``observation``, writes ``logits``, samples ``action`` (an index, as the tabular envs expect)
    and, with ``return_log_prob``, ``action_log_prob``.
    """
    module = TensorOutputModule(policy, in_keys=[observation_key], out_keys=["logits"])
    return ProbabilisticActor(
        module,
        in_keys=["logits"],
        out_keys=[action_key],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=return_log_prob,
    )
