"""CUP's projection loss: constrained update projection (Yang et al. 2022; docs/algorithms.md §CUP)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential
from tensordict.utils import NestedKey

from torchrl_cmdp.objectives.common import SampledPolicyLoss, match_advantage, reduce_per_problem
from torchrl_cmdp.utils import as_hyperparameter, check_count


class CUPProjectionLoss(SampledPolicyLoss):
    """``ℓ_i(θ) = D_i(θ) − c · r_i(θ) · A_i`` per sample, ``D_i = KL(π_θ(·|s_i) ‖ π_mid(·|s_i))``,
    ``r_i = π_θ(a_i|s_i) / π_t(a_i|s_i)`` (docs/algorithms.md §CUP).

    CUP's second step: after a PPO step on the reward alone has moved the policy to ``π_mid``, project it back
    towards the cost constraint while staying close to ``π_mid``. ``A`` is the cost part of the Lagrangian mix,
    ``Σ_k ν_k σ_k Ā_{c,k}`` (``−ν Ā_c`` for a cost: :class:`~torchrl_cmdp.modules.LagrangianAdvantage` with
    ``terms="costs"``), so the loss is OmniSafe's ``c ν r Ā_c + D``; ``c = (1 − γλ_GAE)/(1 − γ)`` (``cost_scale``)
    turns the per-step surrogate into the discounted one of CUP's bound.

    ``π_mid`` is the policy as it is when :meth:`prepare` is called on the batch — before the projection's epochs —
    its distribution parameters kept under the ``reference`` key; ``D`` is torch's analytic KL where it has one,
    else ``r' log r' − (r' − 1)`` with ``r' = π_θ / π_mid``. ``kl_approx`` is ``D`` (detached): a KL stop on this loss
    measures the projection's own move from ``π_mid``.

    Args:
        actor_network: the policy (a ``ProbabilisticTensorDictSequential`` whose last module builds the
            distribution from its parameters).
        cost_scale: ``c > 0`` (OmniSafe: ``(1 − 0.99 · 0.95)/(1 − 0.99) = 5.95``).
        reduction: ``"mean"`` or ``"sum"`` over each problem's samples, the problems summed (docs/conventions.md
            §seeds), or ``"none"`` (per sample).
        problem_dims: the leading independent problems (stacked per-seed networks).
        functional: TorchRL's option, as :class:`~torchrl_cmdp.objectives.LagrangianPGLoss`'s.
    """

    @dataclass
    class _AcceptedKeys(SampledPolicyLoss._AcceptedKeys):
        reference: NestedKey = "reference"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        *,
        cost_scale: float,
        reduction: Literal["mean", "sum", "none"] = "mean",
        problem_dims: int = 0,
        functional: bool = True,
    ) -> None:
        super().__init__()
        self._set_actor(actor_network, functional, reduction)
        self.cost_scale = float(as_hyperparameter(cost_scale, "projection.cost_scale (CUP c)"))
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)

    @property
    def in_keys(self) -> list[NestedKey]:
        return [k for k in super().in_keys if k != self.tensor_keys.reference]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_objective", "kl_approx"]

    @torch.no_grad()
    def prepare(self, batch: TensorDictBase) -> None:
        """Keep the policy as it is now as ``π_mid``: its distribution parameters at the batch's states, under
        ``reference`` (called before the projection's epochs)."""
        params = self.actor_network.get_dist_params(batch.select(*self.actor_network.in_keys).clone())
        keys = self.distribution_module.in_keys
        batch.set(self.tensor_keys.reference, params.select(*keys))

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        reference = self.distribution_module.get_dist(self._get(tensordict, "reference"))
        current = self.distribution(tensordict)
        log_ratio = self.log_ratio(tensordict, current)
        advantage = match_advantage(self._get(tensordict, "advantage"), log_ratio)
        action = self._get(tensordict, "action")
        divergence = self.divergence(
            current, reference, lambda: current.log_prob(action) - reference.log_prob(action), log_ratio
        )
        per_sample = divergence - self.cost_scale * log_ratio.exp() * advantage
        if self.reduction == "none":
            return TensorDict(loss_objective=per_sample, kl_approx=divergence.detach(), batch_size=[])
        weight = self.weights(tensordict, per_sample)
        loss = reduce_per_problem(per_sample, self.reduction, weight, self.problem_dims)
        return TensorDict(loss_objective=loss.sum(), kl_approx=divergence.detach().mean(), batch_size=[])
