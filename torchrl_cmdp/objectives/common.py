"""What the losses share: TorchRL's loss-sum convention and the base of the losses on a policy's samples."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule

from torchrl_cmdp.utils import as_hyperparameter

#: the estimators of ``KL(π_t ‖ π_θ)`` from ``ℓ = log π_θ(a|s) − log π_t(a|s)`` at ``π_t``'s samples
KLEstimator = Literal["log_ratio", "ratio"]
KL_ESTIMATORS: tuple[str, ...] = ("log_ratio", "ratio")


def check_kl_estimator(value: str, name: str) -> str:
    """``value`` if it names one of :data:`KL_ESTIMATORS`, else a one-line error naming ``name``."""
    if value not in KL_ESTIMATORS:
        raise ValueError(f"{name} must be one of {list(KL_ESTIMATORS)}, got {value!r}.")
    return value


def approximate_kl(log_ratio: torch.Tensor, estimator: str) -> torch.Tensor:
    """Per sample, an estimate of ``KL(π_t ‖ π_θ)`` from ``ℓ = log π_θ − log π_t`` at ``π_t``'s actions
    (docs/neural.md §KL): ``"log_ratio"`` ``−ℓ`` (unbiased, of either sign: TorchRL's ``ClipPPOLoss`` ``kl_approx``)
    or ``"ratio"`` ``(e^ℓ − 1) − ℓ`` (unbiased, non-negative, of lower variance)."""
    if estimator == "log_ratio":
        return -log_ratio
    return (log_ratio.exp() - 1.0) - log_ratio


def total_loss(losses: TensorDictBase) -> torch.Tensor:
    """The sum of a loss TensorDict's ``loss_*`` entries (TorchRL's convention for what to back-propagate)."""
    return sum(value for key, value in losses.items() if isinstance(key, str) and key.startswith("loss_"))


def hold_networks(loss: LossModule, functional: bool, **networks: nn.Module) -> None:
    """TorchRL's ``functional`` option (as ``ClipPPOLoss``'s) for each ``name=network``: ``True`` keeps the
    parameters apart (``<name>_params``, put into the network for each call, :func:`parameters_in`); ``False``
    calls the network as it is, with the same parameters and numbers, without that per-call swap (docs/neural.md
    §speed). Sets ``loss._functional``, which the losses' ``functional`` property reads."""
    loss._functional = functional
    for name, network in networks.items():
        if functional:
            loss.convert_to_functional(network, name)
        else:
            setattr(loss, name, network)
            setattr(loss, f"{name}_params", None)
            setattr(loss, f"target_{name}_params", None)


def parameters_in(loss: LossModule, name: str) -> contextlib.AbstractContextManager:
    """Where the network ``name`` runs with the loss's parameters: ``to_module`` in functional form, else nothing."""
    return (
        getattr(loss, f"{name}_params").to_module(getattr(loss, name)) if loss.functional else contextlib.nullcontext()
    )


class SampledPolicyLoss(LossModule):
    """Base of the losses on samples ``(s_i, a_i)`` of the current policy ``π_t`` (``SMDPOLoss``,
    ``LagrangianPGLoss``): the keys (``_AcceptedKeys``: ``action``, ``action_log_prob``, ``advantage``,
    ``sample_weight``), the actor (in functional form or as it is, :meth:`_set_actor`), ``log π_θ(a_i|s_i) −
    log π_t(a_i|s_i)`` and TorchRL's reduction of each independent problem's samples (``Σ w x / Σ w`` for
    ``"mean"``: :func:`reduce_per_problem`)."""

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

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = [getattr(self.tensor_keys, f) for f in self._AcceptedKeys.__dataclass_fields__]
        return keys + [k for k in self.actor_network.in_keys if k not in keys]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_objective", "surrogate", "kl_approx"]

    def _set_actor(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        functional: bool,
        reduction: str = "mean",
        entropy_coeff: float = 0.0,
    ) -> None:
        """Hold the actor (:func:`hold_networks`), the ``reduction`` (``"mean"``, ``"sum"`` or ``"none"``) and the
        entropy term's coefficient (:meth:`entropy_loss`)."""
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}.")
        hold_networks(self, functional, actor_network=actor_network)
        self.reduction = reduction
        self.entropy_coeff = float(as_hyperparameter(entropy_coeff, "entropy_coeff", low_inclusive=True))

    def entropy_loss(
        self, distribution: torch.distributions.Distribution, like: torch.Tensor, problem_dims: int
    ) -> dict[str, torch.Tensor]:
        """``{"loss_entropy": −β · H(π_θ(·|s_i))}`` (TorchRL's name; per sample with ``reduction="none"``, else each
        problem's reduction, the problems summed), ``{}`` while ``entropy_coeff`` ``β`` is 0. ``H`` is the
        distribution's entropy where torch has it, else ``−log π_θ(ã|s)`` at a reparameterised draw ``ã``."""
        if self.entropy_coeff == 0.0:
            return {}
        try:
            entropy = distribution.entropy()
        except NotImplementedError:
            entropy = -distribution.log_prob(distribution.rsample())
        per_sample = -self.entropy_coeff * entropy.reshape(like.shape)
        if self.reduction == "none":
            return {"loss_entropy": per_sample}
        return {"loss_entropy": reduce_per_problem(per_sample, self.reduction, None, problem_dims).sum()}

    @property
    def functional(self) -> bool:  # LossModule's: whether the networks are held in functional form
        return self._functional

    def actor_parameters(self) -> list[torch.Tensor]:
        """The policy's trainable parameters ``θ`` (the functional copy's, or the network's own)."""
        params = self.actor_network_params.values(True, True) if self.functional else self.actor_network.parameters()
        return [p for p in params if p.requires_grad]

    def _get(self, tensordict: TensorDictBase, name: str) -> torch.Tensor:
        key = getattr(self.tensor_keys, name)
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(f"{type(self).__name__} needs the key {key!r} ({name}) in its input tensordict.")
        return value

    def distribution(self, tensordict: TensorDictBase) -> torch.distributions.Distribution:
        """``π_θ(·|s)`` at the samples' states, with the loss's (the actor's) parameters."""
        with parameters_in(self, "actor_network"):
            return self.actor_network.get_dist(tensordict)

    def log_ratio(
        self, tensordict: TensorDictBase, distribution: torch.distributions.Distribution | None = None
    ) -> torch.Tensor:
        """``ℓ_i = log π_θ(a_i|s_i) − log π_t(a_i|s_i)`` (``distribution``: ``π_θ`` at the samples, if made)."""
        distribution = self.distribution(tensordict) if distribution is None else distribution
        log_prob = distribution.log_prob(self._get(tensordict, "action"))
        return log_prob - self._get(tensordict, "sample_log_prob").reshape(log_prob.shape)

    @property
    def distribution_module(self) -> nn.Module:
        """The actor's last module: it builds the distribution from parameters in a tensordict (``loc``/``scale``,
        ``logits``), so a stored policy's distribution is rebuilt without the network."""
        return self.actor_network.module[-1]

    @staticmethod
    def divergence(
        current: torch.distributions.Distribution,
        reference: torch.distributions.Distribution,
        log_ratio: Callable[[], torch.Tensor],
        like: torch.Tensor,
    ) -> torch.Tensor:
        """``KL(π_θ ‖ π_ref)`` per sample, shaped as ``like``: torch's analytic KL where it has one for the pair, else
        the non-negative ``r log r − (r − 1)`` with ``log r = log_ratio()`` (``log π_θ − log π_ref`` at the
        samples' actions, computed only then)."""
        try:
            value = torch.distributions.kl_divergence(current, reference)
        except NotImplementedError:
            moved = log_ratio()
            value = moved.exp() * moved - (moved.exp() - 1.0)
        return value.reshape(like.shape)

    def weights(self, tensordict: TensorDictBase, like: torch.Tensor) -> torch.Tensor | None:
        weight = tensordict.get(self.tensor_keys.sample_weight, None)
        return None if weight is None else weight.reshape(like.shape)


def reduce_per_problem(
    per_sample: torch.Tensor, reduction: str, weight: torch.Tensor | None, problem_dims: int
) -> torch.Tensor:
    """Each problem's samples reduced: ``[*P, ...] → [*P]`` (the leading ``problem_dims``), TorchRL's convention —
    ``"mean"`` is ``Σ w x / Σ w`` (``Σ x / N`` without weights), ``"sum"`` is ``Σ w x``."""
    problems = per_sample.shape[:problem_dims]
    flat = per_sample.reshape(-1, per_sample.shape[problem_dims:].numel())  # [problems, samples]
    if reduction not in ("mean", "sum"):
        raise ValueError(f"reduction must be 'mean' or 'sum' here, got {reduction!r}.")
    if weight is None:
        reduced = flat.mean(-1) if reduction == "mean" else flat.sum(-1)
    else:
        w = weight.reshape(flat.shape)
        reduced = (flat * w).sum(-1)
        if reduction == "mean":
            reduced = reduced / w.sum(-1)
    return reduced.reshape(problems)


def match_advantage(advantage: torch.Tensor, log_ratio: torch.Tensor) -> torch.Tensor:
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
