"""sMDPO: the constrained FMA-PG surrogate with the log-sum-exp mirror map (docs/reference.md §5.1)."""

from __future__ import annotations

import math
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
from torchrl_cmdp.utils import as_hyperparameter, expand_right

Reduction = Literal["mean", "sum", "none"]


class SMDPOLoss(SampledPolicyLoss):
    """The sMDPO surrogate over weighted samples ``i`` of the current policy ``π_t`` (docs/algorithms.md §sMDPO):

    ``ℓ_t(ω) = Σ_i w_i · [A_L(s_i, a_i) · ℓ_i(ω) − (1/η) · k_i(ω)]``,  ``ℓ_i = log π_ω(a_i|s_i) − log π_t(a_i|s_i)``

    with the KL term ``k_i`` estimated by ``−ℓ_i`` (``kl_estimator="log_ratio"``, the paper's
    ``(A_L + 1/η)·ℓ`` form) or by ``(r_i − 1) − ℓ_i`` with ``r_i = exp(ℓ_i)`` (``"ratio"``: non-negative per
    sample and of lower variance, SPMA); both have expectation ``KL(π_t ‖ π_ω)`` under ``π_t``.

    Per sample neither form has a maximum where ``1 + η·A_L ≤ 0`` (the log-ratio form wherever ``A_L ≤ −1/η``;
    the ratio form's derivative ``A_L + 1/η − r/η`` is then negative for every ``r``): with ``clip_epsilon = ε``
    each sample's term ``f(ℓ)`` becomes PPO's pessimistic ``min(f(ℓ), f(clip(ℓ, log(1 − ε), log(1 + ε))))``, which
    stops pulling once ``r`` leaves ``[1 − ε, 1 + ε]`` in the direction that raises ``f`` and still pulls back
    from outside (docs/algorithms.md §sMDPO, bounding the step).
    ``loss_objective = −Σ_problems ℓ_t``: independent problems (the leading dims, the shape of ``eta``) sum, so
    each gets its own gradient.

    * Tabular (expectation form): every ``(s, a)`` with ``w = w(s) π_t(a|s)`` (:func:`tabular_surrogate_samples`).
    * Sample form: collected transitions (``w_i = 1`` and ``reduction="mean"``, or ``w_i = 1/N`` and ``"sum"``).

    Args:
        actor_network: a probabilistic actor (``get_dist``) for ``π_ω``: Categorical, Normal, TanhNormal, ...
        eta: the functional step size ``η > 0`` (float or ``[*B]``, one per independent problem).
        reduction: over the samples of a problem, TorchRL's convention (``reduce_per_problem``): ``"mean"``
            (``Σ_i w_i x_i / Σ_i w_i``; ``(1/N) Σ_i x_i`` without a ``sample_weight`` entry), ``"sum"``
            (``Σ_i w_i x_i``: use it when the weights are the measure, as in the tabular expectation form) or
            ``"none"`` (the per-sample terms ``−w_i x_i``).
        kl_estimator: ``"log_ratio"`` (default, the paper) or ``"ratio"``: ``k_i`` in the surrogate.
        kl_approx: the estimator of the ``kl_approx`` output (what a target KL stops on): ``"ratio"`` (default,
            ``(r − 1) − ℓ``) or ``"log_ratio"`` (``−ℓ``, TorchRL's ``ClipPPOLoss``'s); :func:`approximate_kl`.
        clip_epsilon: ``ε ∈ (0, 1)``: the trust region above, kept as a buffer (annealed in place, as TorchRL's
            ``ClipPPOLoss``'s); ``None`` (default) the unclipped surrogate.
        functional: TorchRL's option (``ClipPPOLoss``'s): ``True`` (default) holds the actor's parameters apart,
            ``False`` calls the actor as it is (the same numbers, less per-call work).
        entropy_coeff: ``β ≥ 0``: adds ``loss_entropy = −β H(π_ω)`` (TorchRL's term; 0, the default: none).

    The advantage may be ``[...]`` or TorchRL's ``[..., 1]`` (what ``GAE`` writes): both give the same loss.
    """

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        eta: float | torch.Tensor,
        *,
        reduction: Reduction = "mean",
        kl_estimator: KLEstimator = "log_ratio",
        kl_approx: KLEstimator = "ratio",
        clip_epsilon: float | None = None,
        functional: bool = True,
        entropy_coeff: float = 0.0,
    ) -> None:
        super().__init__()
        self.kl_estimator = check_kl_estimator(kl_estimator, "kl_estimator")
        self.kl_approx = check_kl_estimator(kl_approx, "kl_approx")
        self._set_actor(actor_network, functional, reduction, entropy_coeff)
        self.register_buffer("eta", as_hyperparameter(eta, "eta"))
        if clip_epsilon is not None and not 0.0 < clip_epsilon < 1.0:
            raise ValueError(f"clip_epsilon must be in (0, 1) or None, got {clip_epsilon}.")
        # a buffer, as TorchRL's ClipPPOLoss keeps it: annealed in place (loss.clip_epsilon.fill_(0.1)); None: no bound
        self.register_buffer(
            "clip_epsilon", None if clip_epsilon is None else torch.tensor(float(clip_epsilon), dtype=torch.float64)
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        distribution = self.distribution(tensordict)
        log_ratio = self.log_ratio(tensordict, distribution)
        advantage = match_advantage(self._get(tensordict, "advantage"), log_ratio)
        eta = expand_right(self.eta.to(advantage), advantage.ndim)
        per_sample = self._per_sample(log_ratio, advantage, eta)
        if self.clip_epsilon is not None:  # PPO's pessimistic bound on the trust region [1 − ε, 1 + ε]
            epsilon = float(self.clip_epsilon)
            low, high = math.log1p(-epsilon), math.log1p(epsilon)
            per_sample = torch.minimum(per_sample, self._per_sample(log_ratio.clamp(low, high), advantage, eta))
        weight = self.weights(tensordict, per_sample)
        with torch.no_grad():
            kl = approximate_kl(log_ratio, self.kl_approx)
        if self.reduction == "none":  # every output per sample (TorchRL's convention), kl_approx included
            weighted = per_sample if weight is None else weight * per_sample
            entropy = self.entropy_loss(distribution, log_ratio, self.eta.ndim)
            return TensorDict(
                loss_objective=-weighted, surrogate=weighted.detach(), kl_approx=kl, **entropy, batch_size=[]
            )
        kl = kl.mean()
        surrogate = reduce_per_problem(per_sample, self.reduction, weight, self.eta.ndim)  # problems: eta's shape
        entropy = self.entropy_loss(distribution, log_ratio, self.eta.ndim)
        return TensorDict(
            loss_objective=-surrogate.sum(), surrogate=surrogate.detach(), kl_approx=kl, **entropy, batch_size=[]
        )

    def _per_sample(self, log_ratio: torch.Tensor, advantage: torch.Tensor, eta: torch.Tensor) -> torch.Tensor:
        """``f(ℓ) = A_L ℓ − k(ℓ)/η`` with ``k`` the chosen KL estimator."""
        ratio_term = log_ratio.exp() - 1.0 if self.kl_estimator == "ratio" else 0.0
        return advantage * log_ratio - (ratio_term - log_ratio) / eta


def tabular_surrogate_samples(probs: torch.Tensor, advantage: torch.Tensor, state_weight: torch.Tensor) -> TensorDict:
    """All ``(s, a)`` pairs as weighted samples for :class:`SMDPOLoss` (the expectation form of docs/reference.md §5.1).

    Returns a TensorDict of batch ``[*B, S, A]`` with ``observation = s``, ``action = a``,
    ``sample_weight = w(s) π_t(a|s)``, ``advantage = A_L(s, a)`` and ``action_log_prob = log π_t(a|s)``.
    """
    *batch, S, A = probs.shape
    states = torch.arange(S).view(S, 1).expand(*batch, S, A)
    actions = torch.arange(A).view(1, A).expand(*batch, S, A)
    return TensorDict(
        observation=states,
        action=actions,
        sample_weight=state_weight.unsqueeze(-1) * probs,
        advantage=advantage,
        action_log_prob=probs.log(),
        batch_size=[*batch, S, A],
    )
