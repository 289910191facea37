"""Primal losses and dual rules by name: an algorithm is a (primal loss × dual rule) pair (docs/neural.md §presets).

The presets of ``recipes/config/safe_control/algorithm`` pick one of each; any loss combines with any rule.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import Any

import torch
from tensordict.nn import ProbabilisticTensorDictSequential
from torchrl.objectives import ClipPPOLoss, LossModule

from torchrl_cmdp.modules.multipliers import (
    COCOB,
    MultiplierUpdateRule,
    OptimizerRule,
    PIDLagrangian,
    ProjectedGradientDescent,
)
from torchrl_cmdp.objectives.smdpo import SMDPOLoss


def _smdpo(actor: ProbabilisticTensorDictSequential, *, eta: float, kl_estimator: str = "log_ratio") -> LossModule:
    return SMDPOLoss(actor, eta=eta, kl_estimator=kl_estimator)  # type: ignore[arg-type]


def _clip_ppo(
    actor: ProbabilisticTensorDictSequential, *, clip_epsilon: float = 0.2, entropy_coeff: float = 0.0
) -> LossModule:
    return ClipPPOLoss(
        actor,
        None,
        clip_epsilon=clip_epsilon,
        entropy_bonus=entropy_coeff > 0,
        entropy_coeff=entropy_coeff if entropy_coeff > 0 else None,
        critic_coeff=None,
        normalize_advantage=False,  # LagrangianAdvantage standardises (or not) before mixing
    )


#: name → builder ``(actor, **hyperparameters) -> LossModule`` reading ``advantage`` (renamed by the trainer).
PRIMAL_LOSSES: dict[str, Callable[..., LossModule]] = {"smdpo": _smdpo, "ppo_clip": _clip_ppo}


def _gradient(*, lr: float) -> MultiplierUpdateRule:
    return ProjectedGradientDescent(lr)


def _cocob(*, alpha: float = 50.0, faithful: bool = True) -> MultiplierUpdateRule:
    return COCOB(alpha, faithful=faithful)


def _optimizer(*, optimizer: str = "adam", lr: float = 0.035) -> MultiplierUpdateRule:
    classes = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD, "rmsprop": torch.optim.RMSprop}
    if optimizer not in classes:
        raise ValueError(f"dual optimizer must be one of {sorted(classes)}, got {optimizer!r}.")
    if not lr > 0:
        raise ValueError(f"dual lr must be in (0, inf), got {lr}.")
    return OptimizerRule(functools.partial(classes[optimizer], lr=lr))


#: name → builder ``(**hyperparameters) -> MultiplierUpdateRule``.
DUAL_RULES: dict[str, Callable[..., MultiplierUpdateRule]] = {
    "gradient": _gradient,
    "cocob": _cocob,
    "pid": PIDLagrangian,
    "optimizer": _optimizer,
}


def make_primal_loss(name: str, actor: ProbabilisticTensorDictSequential, hyperparameters: Mapping[str, Any]):
    """The primal loss ``name`` (one of :data:`PRIMAL_LOSSES`) on ``actor``."""
    return _build(PRIMAL_LOSSES, "primal loss", name, hyperparameters, actor)


def make_dual_rule(name: str, hyperparameters: Mapping[str, Any]) -> MultiplierUpdateRule:
    """The dual rule ``name`` (one of :data:`DUAL_RULES`)."""
    return _build(DUAL_RULES, "dual rule", name, hyperparameters)


def _build(registry: Mapping[str, Callable[..., Any]], what: str, name: str, hp: Mapping[str, Any], *args: Any):
    if name not in registry:
        raise ValueError(f"unknown {what} {name!r}; choose one of {sorted(registry)}.")
    try:
        return registry[name](*args, **dict(hp))
    except TypeError as error:  # an unknown or missing hyperparameter name
        raise ValueError(f"{what} {name!r}: {error}") from None
