"""Neural-network policies: an algorithm is a primal loss × an actor optimiser × a dual rule (docs/neural.md
§presets, docs/algorithms.md).

The registry's neural entries — the neural forms of ``smdpo``, ``gda`` and ``cbp``, and ``smdpo_cocob``,
``ppo_lag``, ``ppo_pid``, ``crpo``, ``cpo`` — share one builder, :func:`neural`; what tells them apart is their
table of defaults (``torchrl_cmdp/conf/hyperparameters/neural_<name>.yaml``): which loss, which optimiser, which
rule, and their hyperparameters. Any loss combines with any optimiser and any rule (``primal.loss``,
``actor_optimizer.name``, ``dual.rule``).
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import torch
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModuleBase
from torchrl.objectives import LossModule

from torchrl_cmdp import optim
from torchrl_cmdp.algorithms.base import Algorithm
from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.modules.multipliers import (
    COCOB,
    CRPOSwitch,
    FixedMultiplier,
    LagrangeMultiplier,
    MultiplierUpdateRule,
    OptimizerRule,
    PIDLagrangian,
    ProjectedGradientDescent,
)
from torchrl_cmdp.objectives.critics import ConstrainedCriticLoss
from torchrl_cmdp.objectives.cup import CUPProjectionLoss
from torchrl_cmdp.objectives.focops import FOCOPSLoss
from torchrl_cmdp.objectives.policy_gradient import LagrangianPGLoss
from torchrl_cmdp.objectives.ppo import PerSampleClipPPOLoss
from torchrl_cmdp.objectives.smdpo import SMDPOLoss
from torchrl_cmdp.optim.cpo import CPOStep
from torchrl_cmdp.optim.natural_gradient import NaturalGradient
from torchrl_cmdp.optim.per_seed import PerSeedStep
from torchrl_cmdp.optim.trust_region import TrustRegionLoss
from torchrl_cmdp.updates.epochs import LossEpochs, StagedUpdate
from torchrl_cmdp.updates.kl_stop import KLStop
from torchrl_cmdp.updates.trust_region import TrustRegionStep
from torchrl_cmdp.utils import as_hyperparameter


def _smdpo(
    actor: ProbabilisticTensorDictSequential,
    problem_dims: int,
    reduction: str,
    *,
    eta: float,
    kl_estimator: str,
    clip_epsilon: float | None,
    kl_approx: str = "ratio",
) -> LossModule:
    return SMDPOLoss(
        actor,
        eta=eta,
        kl_estimator=kl_estimator,
        kl_approx=kl_approx,
        clip_epsilon=clip_epsilon,
        reduction=reduction,  # type: ignore[arg-type]
        functional=False,
    )


def _clip_ppo(
    actor: ProbabilisticTensorDictSequential,
    problem_dims: int,
    reduction: str,
    *,
    clip_epsilon: float,
    entropy_coeff: float,
    kl_approx: str = "log_ratio",
) -> LossModule:
    return PerSampleClipPPOLoss(
        actor,
        None,
        kl_approx=kl_approx,
        clip_epsilon=clip_epsilon,
        entropy_bonus=entropy_coeff > 0,
        entropy_coeff=entropy_coeff if entropy_coeff > 0 else None,
        critic_coeff=None,
        normalize_advantage=False,  # LagrangianAdvantage standardises (or not) before mixing
        reduction=reduction,
        functional=False,
    )


def _policy_gradient(
    actor: ProbabilisticTensorDictSequential, problem_dims: int, reduction: str, *, kl_approx: str = "ratio"
) -> LossModule:
    return LagrangianPGLoss(
        actor,
        kl_approx=kl_approx,
        problem_dims=problem_dims,
        reduction=reduction,  # type: ignore[arg-type]
        functional=False,
    )


def _focops(
    actor: ProbabilisticTensorDictSequential, problem_dims: int, reduction: str, *, temperature: float, kl_bound: float
) -> LossModule:
    return FOCOPSLoss(
        actor,
        temperature=temperature,
        kl_bound=kl_bound,
        problem_dims=problem_dims,
        reduction=reduction,  # type: ignore[arg-type]
        functional=False,
    )


#: name → builder ``(actor, problem_dims, reduction, **hyperparameters) -> LossModule`` reading ``advantage``
#: (renamed to the Lagrangian's); ``reduction`` is ``"none"`` for epochs of minibatches (per-sample outputs, reduced
#: per problem by :class:`~torchrl_cmdp.updates.LossEpochs`), ``"mean"`` for a trust-region step. The losses call the
#: actor as it is (``functional=False``: the same parameters and numbers, less work per call; docs/neural.md §speed).
PRIMAL_LOSSES: dict[str, Callable[..., LossModule]] = {
    "smdpo": _smdpo,
    "ppo_clip": _clip_ppo,
    "policy_gradient": _policy_gradient,
    "focops": _focops,
}


def _adam(params: Iterable[torch.Tensor], problem_dims: int, *, lr: float) -> torch.optim.Optimizer:
    """Adam; on stacked per-problem parameters :class:`~torchrl_cmdp.optim.ProblemAdam` (a step count per seed)."""
    lr = float(as_hyperparameter(lr, "actor_optimizer.lr"))
    return optim.ProblemAdam(params, lr, problem_dims) if problem_dims else torch.optim.Adam(params, lr=lr)


def _trust_region(step_class: type[NaturalGradient]) -> Callable[..., torch.optim.Optimizer]:
    """The builder of a KL-trust-region step (``NaturalGradient`` for GDA and CRPO, ``CPOStep`` for CPO)."""

    def build(
        params: Iterable[torch.Tensor],
        problem_dims: int,
        *,
        max_kl: float,
        damping: float,
        cg_iters: int,
        backtrack_steps: int,
        backtrack_coeff: float,
        fisher_subsample: int,
        **options: Any,  # the step's own (CPOStep: cost_horizon)
    ) -> torch.optim.Optimizer:
        return step_class(
            params,
            max_kl=max_kl,
            damping=damping,
            cg_iters=cg_iters,
            backtrack_steps=backtrack_steps,
            backtrack_coeff=backtrack_coeff,
            problem_dims=problem_dims,
            fisher_subsample=fisher_subsample,
            **options,
        )

    return build


def _cocob_optimizer(
    params: Iterable[torch.Tensor], problem_dims: int, *, alpha: float, eps: float, faithful: bool
) -> torch.optim.Optimizer:
    return optim.COCOB(params, alpha=alpha, eps=eps, faithful=faithful)


#: the primal losses a trust-region optimiser can step: :class:`~torchrl_cmdp.optim.trust_region.TrustRegionLoss`s,
#: which make its problem (``trust_region_problem``: the surrogate and the KL from the policy before the step)
TRUST_REGION_LOSSES = ("policy_gradient",)
#: the actor optimisers that take a trust-region step on the whole batch instead of epochs of minibatches
TRUST_REGION_OPTIMIZERS = ("natural_gradient", "cpo")

#: name → builder ``(actor parameters, problem_dims, **hyperparameters) -> optimiser`` of the policy's step.
ACTOR_OPTIMIZERS: dict[str, Callable[..., torch.optim.Optimizer]] = {
    "adam": _adam,
    "natural_gradient": _trust_region(NaturalGradient),
    "cpo": _trust_region(CPOStep),
    "cocob": _cocob_optimizer,
}


def _gradient(*, lr: float) -> MultiplierUpdateRule:
    return ProjectedGradientDescent(lr)


def _cocob(*, alpha: float, faithful: bool, restart: bool = False, projected: bool = False) -> MultiplierUpdateRule:
    return COCOB(alpha, faithful=faithful, restart=restart, projected=projected)


def _crpo(*, tolerance: float) -> MultiplierUpdateRule:
    return CRPOSwitch(tolerance)


#: the torch optimisers the ``optimizer`` dual rule steps λ with (``dual.optimizer``)
DUAL_OPTIMIZERS = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD, "rmsprop": torch.optim.RMSprop}


def _optimizer(*, optimizer: str, lr: float) -> MultiplierUpdateRule:
    classes = DUAL_OPTIMIZERS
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
    "crpo": _crpo,
    "none": FixedMultiplier,
}


def make_primal_loss(
    name: str,
    actor: ProbabilisticTensorDictSequential,
    hyperparameters: Mapping[str, Any],
    problem_dims: int = 0,
    reduction: str = "mean",
) -> LossModule:
    """The primal loss ``name`` (one of :data:`PRIMAL_LOSSES`) on ``actor``."""
    return _build(PRIMAL_LOSSES, "primal loss", name, hyperparameters, actor, problem_dims, reduction)


def make_optimizer(
    name: str, params: Iterable[torch.Tensor], hyperparameters: Mapping[str, Any], problem_dims: int = 0
) -> torch.optim.Optimizer:
    """The optimiser ``name`` (one of :data:`ACTOR_OPTIMIZERS`: the policy's, and Adam for the critics) on
    ``params``."""
    return _build(ACTOR_OPTIMIZERS, "actor optimizer", name, hyperparameters, params, problem_dims)


def make_dual_rule(name: str, hyperparameters: Mapping[str, Any]) -> MultiplierUpdateRule:
    """The dual rule ``name`` (one of :data:`DUAL_RULES`)."""
    return _build(DUAL_RULES, "dual rule", name, hyperparameters)


def _build(registry: Mapping[str, Callable[..., Any]], what: str, name: str, hp: Mapping[str, Any], *args: Any):
    if name not in registry:
        raise ValueError(f"unknown {what} {name!r}; choose one of {sorted(registry)}.")
    try:
        return registry[name](*args, **dict(hp))
    except TypeError as error:  # an unknown or missing hyperparameter name
        missing = re.findall(r"'(\w+)'", str(error).split("argument", 1)[-1]) if "missing" in str(error) else []
        if missing:  # a section switched to another entry without that entry's settings
            section = {"primal loss": "primal", "actor optimizer": "actor_optimizer", "dual rule": "dual"}[what]
            wanted = ", ".join(f"algorithm.{section}.{m}" for m in missing)
            raise ValueError(f"{what} {name!r} needs {wanted} (the presets that use it set them all).") from None
        raise ValueError(f"{what} {name!r}: {error}") from None


@dataclass
class NeuralParts:
    """An algorithm's parts for a neural policy: the primal update (the Lagrangian advantage and epochs of the
    loss), the multipliers with their dual rule, and when the dual step comes (``"next"``: before the primal)."""

    primal_update: LossEpochs | StagedUpdate
    multiplier: LagrangeMultiplier
    multiplier_timing: str


def neural(
    actor: TensorDictModuleBase,
    critic_loss: ConstrainedCriticLoss,
    critic_optimizer: torch.optim.Optimizer,
    constraints: ConstraintSet,
    problem_shape: tuple[int, ...],
    samples_per_problem: int,
    device: torch.device | str = "cpu",
    *,
    primal: Mapping[str, Any],
    actor_optimizer: Mapping[str, Any],
    dual: Mapping[str, Any],
    epochs: int,
    minibatch_size: int,
    max_grad_norm: float,
    target_kl: float | None,
    kl_check: str,
    initial_multiplier: float,
    max_multiplier: float,
    multiplier_timing: str,
    lagrangian: Mapping[str, Any],
) -> NeuralParts:
    """``primal = {"loss": name, **its hyperparameters}`` on the Lagrangian advantage (``lagrangian``: its
    standardisation and rescaling), stepped by ``actor_optimizer = {"name": name, **its hyperparameters}`` over
    ``epochs`` passes of minibatches (a ``natural_gradient`` step takes the whole batch once; the epochs then train
    the critics); ``dual = {"rule": name, **its hyperparameters}`` on ``λ ∈ [0, max_multiplier]`` from
    ``initial_multiplier`` (docs/neural.md §presets, docs/algorithms.md)."""
    primal, dual, stepper = dict(primal), dict(dual), dict(actor_optimizer)
    problem_dims = len(problem_shape)
    optimizer_name, loss_name = stepper.pop("name"), primal.pop("loss")
    trust_region = optimizer_name in TRUST_REGION_OPTIMIZERS
    optimizer = make_optimizer(optimizer_name, actor.parameters(), stepper, problem_dims)
    loss = make_primal_loss(loss_name, actor, primal, problem_dims, "mean" if trust_region else "none")
    if trust_region and not isinstance(loss, TrustRegionLoss):
        raise ValueError(
            f"algorithm.actor_optimizer.name={optimizer_name} needs a primal loss that gives the policy's "
            f"distribution and KL (its trust region): algorithm.primal.loss={'|'.join(TRUST_REGION_LOSSES)}, got "
            f"{loss_name!r}; the first-order optimizers (adam, cocob) take any loss."
        )
    loss.set_keys(advantage="lagrangian_advantage")
    rule = make_dual_rule(dual.pop("rule"), dual)
    multiplier = LagrangeMultiplier(
        constraints, rule, max_multiplier, problem_shape, initial_multiplier=initial_multiplier
    ).to(device)
    update = LossEpochs(
        actor,
        loss,
        critic_loss,
        LagrangianAdvantage(constraints, **lagrangian),
        None if trust_region else PerSeedStep(optimizer, max_grad_norm, problem_dims),
        PerSeedStep(critic_optimizer, max_grad_norm, problem_dims),
        samples_per_problem=samples_per_problem,
        epochs=epochs,
        minibatch_size=minibatch_size,
        trust_region=TrustRegionStep(loss, optimizer, constraints, problem_dims) if trust_region else None,
        kl_stop=KLStop(target_kl, kl_check),
        problem_dims=problem_dims,
    )
    return NeuralParts(update, multiplier, multiplier_timing)


def cup(
    actor: TensorDictModuleBase,
    critic_loss: ConstrainedCriticLoss,
    critic_optimizer: torch.optim.Optimizer,
    constraints: ConstraintSet,
    problem_shape: tuple[int, ...],
    samples_per_problem: int,
    device: torch.device | str = "cpu",
    *,
    primal: Mapping[str, Any],
    projection: Mapping[str, Any],
    actor_optimizer: Mapping[str, Any],
    dual: Mapping[str, Any],
    epochs: int,
    minibatch_size: int,
    max_grad_norm: float,
    target_kl: float | None,
    kl_check: str,
    initial_multiplier: float,
    max_multiplier: float,
    multiplier_timing: str,
    lagrangian: Mapping[str, Any],
) -> NeuralParts:
    """CUP (Yang et al. 2022; docs/algorithms.md §CUP) in two stages on each batch: :func:`neural`'s update on the
    reward advantage alone (``primal``: PPO's clipped loss, the critics trained there), then the projection —
    :class:`~torchrl_cmdp.objectives.CUPProjectionLoss` on the cost part of the mix with the multipliers,
    ``projection = {"cost_scale": c, "epochs": n}`` epochs by the same actor optimiser, no critics — each stopping on
    ``target_kl`` after an epoch. The multiplier steps as :func:`neural`'s (``dual``)."""
    if actor_optimizer["name"] in TRUST_REGION_OPTIMIZERS:
        raise ValueError(
            f"algorithm.actor_optimizer.name={actor_optimizer['name']}: CUP's two stages step with a first-order "
            "optimizer (adam, cocob)."
        )
    args = (actor, critic_loss, critic_optimizer, constraints, problem_shape, samples_per_problem, device)
    reward_only = {**lagrangian, "terms": "reward"}  # the first stage: PPO on A_r
    improvement = neural(
        *args, primal=primal, actor_optimizer=actor_optimizer, dual=dual, epochs=epochs, minibatch_size=minibatch_size,
        max_grad_norm=max_grad_norm, target_kl=target_kl, kl_check=kl_check, initial_multiplier=initial_multiplier,
        max_multiplier=max_multiplier, multiplier_timing=multiplier_timing, lagrangian=reward_only,
    )  # fmt: skip
    problem_dims, projection = len(problem_shape), dict(projection)
    loss = CUPProjectionLoss(
        actor, cost_scale=projection.pop("cost_scale"), problem_dims=problem_dims, reduction="none", functional=False
    )
    loss.set_keys(advantage="lagrangian_advantage")
    first = improvement.primal_update
    second = LossEpochs(
        actor,
        loss,
        None,
        LagrangianAdvantage(
            constraints,
            standardize=lagrangian["standardize"],
            standardize_costs=lagrangian["standardize"],
            terms="costs",
        ),
        PerSeedStep(first.actor_optimizer, max_grad_norm, problem_dims),
        None,
        samples_per_problem=samples_per_problem,
        epochs=projection.pop("epochs"),
        minibatch_size=minibatch_size,
        kl_stop=KLStop(target_kl, "epoch"),
        problem_dims=problem_dims,
        prefix="projection_",
    )
    return NeuralParts(StagedUpdate(first, second), improvement.multiplier, improvement.multiplier_timing)


#: The neural-only entries of the registry (sMDPO's, GDA's and CBP's neural forms are their own entries').
SMDPO_COCOB = Algorithm("smdpo_cocob", neural=neural)
PPO_LAGRANGIAN = Algorithm("ppo_lag", neural=neural)
PPO_PID = Algorithm("ppo_pid", neural=neural)
CRPO = Algorithm("crpo", neural=neural)
CPO = Algorithm("cpo", neural=neural)
FOCOPS = Algorithm("focops", neural=neural)
CUP = Algorithm("cup", neural=cup)
