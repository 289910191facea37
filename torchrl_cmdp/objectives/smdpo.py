"""sMDPO: the constrained FMA-PG surrogate with the log-sum-exp mirror map (docs/reference.md §5.1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule
from torchrl.objectives.utils import _reduce

from torchrl_cmdp.utils import as_hyperparameter, expand_right

Reduction = Literal["mean", "sum", "none"]
KLEstimator = Literal["log_ratio", "ratio"]


class SMDPOLoss(LossModule):
    """The sMDPO surrogate over weighted samples ``i`` of the current policy ``π_t`` (docs/algorithms.md §sMDPO):

    ``ℓ_t(ω) = Σ_i w_i · [A_L(s_i, a_i) · ℓ_i(ω) − (1/η) · k_i(ω)]``,  ``ℓ_i = log π_ω(a_i|s_i) − log π_t(a_i|s_i)``

    with the KL term ``k_i`` estimated by ``−ℓ_i`` (``kl_estimator="log_ratio"``, the paper's
    ``(A_L + 1/η)·ℓ`` form) or by ``(r_i − 1) − ℓ_i`` with ``r_i = exp(ℓ_i)`` (``"ratio"``: non-negative per
    sample and of lower variance, SPMA); both have expectation ``KL(π_t ‖ π_ω)`` under ``π_t``.
    ``loss_objective = −Σ_problems ℓ_t``: independent problems (the leading dims, the shape of ``eta``) sum, so
    each gets its own gradient.

    * Tabular (expectation form): every ``(s, a)`` with ``w = w(s) π_t(a|s)`` (:func:`tabular_surrogate_samples`).
    * Sample form: collected transitions (``w_i = 1`` and ``reduction="mean"``, or ``w_i = 1/N`` and ``"sum"``).

    Args:
        actor_network: a probabilistic actor (``get_dist``) for ``π_ω``: Categorical, Normal, TanhNormal, ...
        eta: the functional step size ``η > 0`` (float or ``[*B]``, one per independent problem).
        reduction: over the samples of a problem, TorchRL's (``torchrl.objectives.utils._reduce``): ``"mean"``
            (``Σ_i w_i x_i / Σ_i w_i``; ``(1/N) Σ_i x_i`` without a ``sample_weight`` entry), ``"sum"``
            (``Σ_i w_i x_i``: use it when the weights are the measure, as in the tabular expectation form) or
            ``"none"`` (the per-sample terms ``−w_i x_i``).
        kl_estimator: ``"log_ratio"`` (default, the paper) or ``"ratio"``.

    The advantage may be ``[...]`` or TorchRL's ``[..., 1]`` (what ``GAE`` writes): both give the same loss.
    """

    @dataclass
    class _AcceptedKeys:
        action: NestedKey = "action"
        sample_log_prob: NestedKey = "action_log_prob"
        advantage: NestedKey = "advantage"
        sample_weight: NestedKey = "sample_weight"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    actor_network: ProbabilisticTensorDictSequential
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        eta: float | torch.Tensor,
        *,
        reduction: Reduction = "mean",
        kl_estimator: KLEstimator = "log_ratio",
    ) -> None:
        super().__init__()
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}.")
        if kl_estimator not in ("log_ratio", "ratio"):
            raise ValueError(f"kl_estimator must be 'log_ratio' or 'ratio', got {kl_estimator!r}.")
        self.convert_to_functional(actor_network, "actor_network")
        self.register_buffer("eta", as_hyperparameter(eta, "eta"))
        self.reduction = reduction
        self.kl_estimator = kl_estimator

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = [getattr(self.tensor_keys, f) for f in self._AcceptedKeys.__dataclass_fields__]
        return keys + [k for k in self.actor_network.in_keys if k not in keys]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_objective", "surrogate", "kl_approx"]

    def _get(self, tensordict: TensorDictBase, name: str) -> torch.Tensor:
        key = getattr(self.tensor_keys, name)
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(f"SMDPOLoss needs the key {key!r} ({name}) in its input tensordict.")
        return value

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        with self.actor_network_params.to_module(self.actor_network):
            dist = self.actor_network.get_dist(tensordict)
        log_prob = dist.log_prob(self._get(tensordict, "action"))
        log_ratio = log_prob - self._get(tensordict, "sample_log_prob").reshape(log_prob.shape)
        advantage = _match_advantage(self._get(tensordict, "advantage"), log_ratio)
        eta = expand_right(self.eta.to(advantage), advantage.ndim)
        ratio_term = log_ratio.exp() - 1.0 if self.kl_estimator == "ratio" else 0.0
        per_sample = advantage * log_ratio - (ratio_term - log_ratio) / eta
        weight = tensordict.get(self.tensor_keys.sample_weight, None)
        weight = None if weight is None else weight.reshape(per_sample.shape)
        with torch.no_grad():
            kl = ((log_ratio.exp() - 1.0) - log_ratio).mean()
        if self.reduction == "none":
            weighted = per_sample if weight is None else weight * per_sample
            return TensorDict(loss_objective=-weighted, surrogate=weighted.detach(), kl_approx=kl, batch_size=[])
        n = self.eta.ndim  # TorchRL's reduction per problem: Σ w x / Σ w ("mean") or Σ w x ("sum")
        flat = per_sample.reshape(-1, per_sample.shape[n:].numel())  # [problems, samples]
        if weight is None:
            surrogate = torch.vmap(lambda x: _reduce(x, self.reduction))(flat)
        else:
            surrogate = torch.vmap(lambda x, w: _reduce(x, self.reduction, weights=w))(flat, weight.reshape(flat.shape))
        surrogate = surrogate.reshape(per_sample.shape[:n])
        return TensorDict(loss_objective=-surrogate.sum(), surrogate=surrogate.detach(), kl_approx=kl, batch_size=[])


def _match_advantage(advantage: torch.Tensor, log_ratio: torch.Tensor) -> torch.Tensor:
    """``advantage`` as ``log_ratio``'s shape: a trailing singleton (TorchRL's ``[..., 1]``) is dropped; any
    other mismatch is an error rather than a silent broadcast."""
    if advantage.shape == log_ratio.shape:
        return advantage
    if advantage.shape[-1:] == (1,) and advantage.shape[:-1] == log_ratio.shape:
        return advantage.squeeze(-1)
    raise ValueError(
        f"advantage of shape {tuple(advantage.shape)} does not match the log-probabilities "
        f"{tuple(log_ratio.shape)} (expected that shape, or that shape with a trailing 1)."
    )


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
