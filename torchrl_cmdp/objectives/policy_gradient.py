"""The Lagrangian policy-gradient loss: the surrogate GDA and CBP differentiate (docs/algorithms.md §GDA, §CBP)."""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential

from torchrl_cmdp.objectives.common import (
    KLEstimator,
    SampledPolicyLoss,
    approximate_kl,
    check_kl_estimator,
    match_advantage,
    reduce_per_problem,
)
from torchrl_cmdp.optim.natural_gradient import mean_kl
from torchrl_cmdp.optim.trust_region import TrustRegionProblem
from torchrl_cmdp.utils import check_count

Reduction = Literal["mean", "sum"]


class LagrangianPGLoss(SampledPolicyLoss):
    """``ℓ(θ) = −Σ_p L_p(θ)``, ``L_p(θ) = reduce_i(w_i · r_i(θ) · A_L,i)``, ``r_i = π_θ(a_i|s_i) / π_t(a_i|s_i)``.

    The importance-weighted surrogate of the Lagrangian ``J_r − Σ_k λ_k J_{c,k}`` (cost form): at ``θ = θ_t`` its
    gradient is the policy gradient of the Lagrangian, ``E[∇ log π · A_L]`` (docs/algorithms.md §GDA). GDA steps on
    it by natural gradient (:class:`~torchrl_cmdp.optim.NaturalGradient`), CBP by coin betting
    (:class:`~torchrl_cmdp.optim.COCOB`).

    The reduction over a problem's samples is TorchRL's convention (``reduce_per_problem``): ``"mean"`` is
    ``Σ w x / Σ w`` (``Σ x / N`` without a ``sample_weight`` entry), ``"sum"`` is ``Σ w x``. The leading
    ``problem_dims`` dims of the input are independent problems (stacked per-seed networks), reduced separately
    and summed (every loss's convention here, docs/conventions.md §seeds: a step on ``ℓ`` gives each problem the
    gradient of its own surrogate).

    Outputs: ``loss_objective`` (scalar), ``surrogate`` (``[*P]``, differentiable: the per-problem objective a
    trust-region step line-searches) and ``kl_approx`` (the mean of ``(r − 1) − log r``, detached; ``kl_approx=
    "log_ratio"``: of ``−log r``, :func:`~torchrl_cmdp.objectives.common.approximate_kl`); with
    ``reduction="none"`` each of them per sample (``w r A_L`` and its negative), as
    :class:`~torchrl_cmdp.updates.LossEpochs` reads them. ``functional``: TorchRL's option (``ClipPPOLoss``'s):
    ``True`` (default) holds the actor's parameters apart, ``False`` calls the actor as it is (the same numbers).
    ``entropy_coeff`` ``β ≥ 0`` adds ``loss_entropy = −β H(π_θ)`` (TorchRL's term; 0, the default: none).
    """

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        *,
        reduction: Reduction = "mean",
        problem_dims: int = 0,
        functional: bool = True,
        entropy_coeff: float = 0.0,
        kl_approx: KLEstimator = "ratio",
    ) -> None:
        super().__init__()
        self._set_actor(actor_network, functional, reduction, entropy_coeff)
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)
        self.kl_approx = check_kl_estimator(kl_approx, "kl_approx")

    def _per_problem(self, per_sample: torch.Tensor, weight: torch.Tensor | None) -> torch.Tensor:
        return reduce_per_problem(per_sample, self.reduction, weight, self.problem_dims)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        distribution = self.distribution(tensordict)
        log_ratio = self.log_ratio(tensordict, distribution)
        advantage = match_advantage(self._get(tensordict, "advantage"), log_ratio)
        ratio = log_ratio.exp()
        weight = self.weights(tensordict, ratio)
        entropy = self.entropy_loss(distribution, log_ratio, self.problem_dims)
        with torch.no_grad():
            kl = approximate_kl(log_ratio, self.kl_approx)
        if self.reduction == "none":  # every output per sample (TorchRL's convention), kl_approx included
            weighted = ratio * advantage if weight is None else weight * ratio * advantage
            return TensorDict(loss_objective=-weighted, surrogate=weighted, kl_approx=kl, **entropy, batch_size=[])
        surrogate = self._per_problem(ratio * advantage, weight)
        return TensorDict(
            loss_objective=-surrogate.sum(), surrogate=surrogate, kl_approx=kl.mean(), **entropy, batch_size=[]
        )

    def ratio_weighted_mean(self, tensordict: TensorDictBase, values: torch.Tensor) -> torch.Tensor:
        """``reduce_i(w_i r_i(θ) v_{i,k})`` per problem and column of ``values [*P, ..., K]`` → ``[*P, K]``: the
        surrogate of other signals than the Lagrangian (CPO's linearised costs)."""
        ratio = self.log_ratio(tensordict).exp()
        weight = self.weights(tensordict, ratio)
        columns = [
            self._per_problem(ratio * values[..., k].reshape(ratio.shape), weight) for k in range(values.shape[-1])
        ]
        return torch.stack(columns, -1)

    def trust_region_problem(
        self, tensordict: TensorDictBase, fisher_subsample: int = 1, cost_values: torch.Tensor | None = None
    ) -> TrustRegionProblem:
        """What a trust-region optimiser's ``step`` takes on this batch (the
        :class:`~torchrl_cmdp.optim.trust_region.TrustRegionLoss` contract): the per-problem ``−surrogate``, the
        mean ``KL(π_t ‖ π_θ)`` from the policy as it is now (the reference, taken once without gradients), the same
        KL on every ``fisher_subsample``-th sample and, given ``cost_values [*P, ..., K]``, their
        :meth:`ratio_weighted_mean` (CPO's linearised costs). Each call builds a new graph, as the optimiser's
        several evaluations need."""
        batch = tensordict
        fisher_batch = batch[..., ::fisher_subsample] if fisher_subsample > 1 else batch
        with torch.no_grad():
            reference, fisher_reference = self.distribution(batch), self.distribution(fisher_batch)
        return TrustRegionProblem(
            loss=lambda: -self(batch)["surrogate"],
            kl=lambda: self.kl(batch, reference),
            fisher_kl=lambda: self.kl(fisher_batch, fisher_reference),
            cost=None if cost_values is None else lambda: self.ratio_weighted_mean(batch, cost_values),
        )

    def kl(self, tensordict: TensorDictBase, reference: torch.distributions.Distribution) -> torch.Tensor:
        """Per-problem mean ``KL(π_ref ‖ π_θ)`` over the samples (``[*P]``; analytic where torch has it)."""
        current = self.distribution(tensordict)
        per_sample = mean_kl(
            reference,
            current,
            self._get(tensordict, "action"),
            self._get(tensordict, "sample_log_prob"),
        )
        n = self.problem_dims
        return per_sample.flatten(n).mean(-1) if per_sample.ndim > n else per_sample
