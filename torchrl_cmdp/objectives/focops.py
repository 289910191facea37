"""FOCOPS's projection loss: first-order constrained optimisation in policy space (Zhang, Vuong & Ross 2020;
docs/algorithms.md §FOCOPS)."""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential
from tensordict.utils import NestedKey

from torchrl_cmdp.objectives.common import SampledPolicyLoss, match_advantage, reduce_per_problem
from torchrl_cmdp.utils import as_hyperparameter, check_count


class FOCOPSLoss(SampledPolicyLoss):
    """``ℓ_i(θ) = (D_i(θ) − r_i(θ) · A_L,i / λ_F) · 1[D_i(θ) ≤ δ]`` per sample, with
    ``D_i = KL(π_θ(·|s_i) ‖ π_t(·|s_i))`` and ``r_i = π_θ(a_i|s_i) / π_t(a_i|s_i)`` (docs/algorithms.md §FOCOPS).

    FOCOPS first solves the constrained step in the space of policies, ``π* ∝ π_t · exp(A_L / λ_F)`` for the
    Lagrangian advantage ``A_L`` (here the mixed ``A_r − Σ_k ν_k A_{c,k}``, rescaled by ``1 + Σν`` as OmniSafe
    does), then projects it onto the network by minimising ``KL(π_θ ‖ π*)``; at a state that equals, up to a
    constant, ``D(θ) − E_{a∼π_θ}[A_L] / λ_F``, estimated on π_t's samples as above. A state whose policy has moved
    farther than ``δ`` from ``π_t`` drops out (the indicator, taken without gradient): its trust region is spent.

    ``π_t`` is read from the batch, not recomputed: the distribution parameters the collector stored with each
    sample (``loc``/``scale``, ``logits``: the actor's distribution module's keys), so ``D`` is measured from the
    policy that collected the batch throughout the epochs. ``D`` is torch's analytic KL where it has one for the
    pair, else the non-negative sampled ``r log r − (r − 1)``.

    Args:
        actor_network: the policy (a ``ProbabilisticTensorDictSequential`` whose last module builds the
            distribution from its parameters).
        temperature: ``λ_F > 0`` (FOCOPS's λ, OmniSafe's ``focops_lam``: 1.5).
        kl_bound: ``δ > 0``, the per-state bound (OmniSafe's ``focops_eta``: 0.02).
        reduction: ``"mean"`` or ``"sum"`` over each problem's samples, the problems summed (docs/conventions.md
            §seeds), or ``"none"`` (per sample).
        problem_dims: the leading independent problems (stacked per-seed networks).
        functional: TorchRL's option, as :class:`~torchrl_cmdp.objectives.LagrangianPGLoss`'s.
        entropy_coeff: ``β ≥ 0``: adds ``loss_entropy = −β H(π_θ)`` (OmniSafe's ``entropy_coef``; 0: none).

    Outputs: ``loss_objective``, ``surrogate`` (``r · A_L``), ``focops_kl`` (``D``, detached) and ``kl_approx``
    (``(r − 1) − log r``, detached: the estimator the other losses' ``target_kl`` reads).
    """

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        *,
        temperature: float = 1.5,
        kl_bound: float = 0.02,
        reduction: Literal["mean", "sum", "none"] = "mean",
        problem_dims: int = 0,
        functional: bool = True,
        entropy_coeff: float = 0.0,
    ) -> None:
        super().__init__()
        self._set_actor(actor_network, functional, reduction, entropy_coeff)
        self.temperature = float(as_hyperparameter(temperature, "primal.temperature (FOCOPS lambda)"))
        self.kl_bound = float(as_hyperparameter(kl_bound, "primal.kl_bound (FOCOPS delta)"))
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = super().in_keys
        return [*keys, *(k for k in self.distribution_module.in_keys if k not in keys)]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_objective", "surrogate", "focops_kl", "kl_approx"]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        with torch.no_grad():  # π_t from the parameters stored with the samples, before the actor writes its own
            reference = self.distribution_module.get_dist(tensordict.copy())
        current = self.distribution(tensordict)
        log_ratio = self.log_ratio(tensordict, current)
        advantage = match_advantage(self._get(tensordict, "advantage"), log_ratio)
        ratio = log_ratio.exp()
        divergence = self.divergence(current, reference, lambda: log_ratio, log_ratio)
        inside = (divergence.detach() <= self.kl_bound).to(log_ratio.dtype)
        per_sample = (divergence - ratio * advantage / self.temperature) * inside
        entropy = self.entropy_loss(current, log_ratio, self.problem_dims)
        with torch.no_grad():
            kl = (ratio - 1.0) - log_ratio
        if self.reduction == "none":
            return TensorDict(
                loss_objective=per_sample, surrogate=ratio * advantage, focops_kl=divergence.detach(), kl_approx=kl,
                **entropy, batch_size=[],
            )  # fmt: skip
        weight = self.weights(tensordict, ratio)
        loss = reduce_per_problem(per_sample, self.reduction, weight, self.problem_dims)
        surrogate = reduce_per_problem(ratio * advantage, self.reduction, weight, self.problem_dims)
        return TensorDict(
            loss_objective=loss.sum(), surrogate=surrogate, focops_kl=divergence.detach().mean(), kl_approx=kl.mean(),
            **entropy, batch_size=[],
        )  # fmt: skip
