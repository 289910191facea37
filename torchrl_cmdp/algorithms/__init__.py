"""The algorithms as registry entries, each building its parts per policy kind (tabular, linear, neural) for the
one primal-dual protocol of the trainers (docs/algorithms.md §registry): the paper's sMDPO, GDA and CBP, and the
neural baselines sMDPO-COCOB, PPO-Lagrangian, CPPO-PID, CRPO and CPO."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from torchrl_cmdp.algorithms import cbp, gda, neural, smdpo
from torchrl_cmdp.algorithms.base import (
    Algorithm,
    AppendToHistory,
    LinearParts,
    NoFormError,
    TabularParts,
    nest_sections,
)
from torchrl_cmdp.algorithms.gda import dirichlet_initial_policies
from torchrl_cmdp.algorithms.schema import neural_schema
from torchrl_cmdp.algorithms.smdpo import LinearSMDPOStep
from torchrl_cmdp.conf.checks import check_settings, flatten_sections
from torchrl_cmdp.envs.tabular import TabularCMDP

#: name → :class:`Algorithm`; defaults in ``torchrl_cmdp/conf/hyperparameters``.
ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        smdpo.ALGORITHM,
        gda.ALGORITHM,
        cbp.ALGORITHM,
        neural.SMDPO_COCOB,
        neural.PPO_LAGRANGIAN,
        neural.PPO_PID,
        neural.CRPO,
        neural.CPO,
        neural.FOCOPS,
        neural.CUP,
    )
}


def algorithms_with(kind: str) -> list[str]:
    """The names of the algorithms with a ``kind`` form (``"tabular"``: the paper's three)."""
    return [name for name, a in ALGORITHMS.items() if getattr(a, kind) is not None]


def neural_hyperparameter_schema() -> dict:
    """Every neural preset setting's rule (``algorithms/schema.py``), with the registry's names as the choices."""
    names = (neural.PRIMAL_LOSSES, neural.ACTOR_OPTIMIZERS, neural.DUAL_RULES, neural.DUAL_OPTIMIZERS)
    return neural_schema(*(tuple(n) for n in names))


def get_algorithm(name: str) -> Algorithm:
    """Look up an algorithm by name, with a clear error for unknown names."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {sorted(ALGORITHMS)}.")
    return ALGORITHMS[name]


def check_hyperparameters(
    name: str, hyperparameters: Mapping[str, Any] | None = None, setting: str = "model_based"
) -> dict[str, Any]:
    """The paper's defaults of ``name`` for ``setting`` updated with ``hyperparameters`` (unknown names are
    rejected, naming the accepted ones)."""
    try:
        defaults = get_algorithm(name).defaults(setting)
    except NoFormError as err:  # name the algorithms that have that form
        raise ValueError(f"{str(err)[:-1]}; the {err.kind} ones: {', '.join(algorithms_with(err.kind))}.") from None
    unknown = set(hyperparameters or {}) - set(defaults)
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) {sorted(unknown)} for algorithm {name!r}; accepted: {sorted(defaults)}."
        )
    merged = dict(defaults)
    for key, value in (hyperparameters or {}).items():  # a nested section (a neural preset's primal, dual) merges
        both = isinstance(value, Mapping) and isinstance(defaults[key], Mapping)
        merged[key] = {**defaults[key], **value} if both else value
    if setting == "neural":  # every setting's allowed values (algorithms/schema.py), before any part is built
        schema = neural_schema(
            tuple(neural.PRIMAL_LOSSES),
            tuple(neural.ACTOR_OPTIMIZERS),
            tuple(neural.DUAL_RULES),
            tuple(neural.DUAL_OPTIMIZERS),
        )
        check_settings(merged, schema, prefix="algorithm.")
    return merged


def preset_loss(name: str, actor: Any, problem_dims: int = 0, reduction: str = "mean") -> Any:
    """The primal loss of the neural preset ``name`` on ``actor``, with the preset's tuned settings (e.g. sMDPO's
    η 2.45, ratio KL estimator, clip 0.29; docs/neural.md §presets), its advantage key set to the Lagrangian
    advantage (``lagrangian_advantage``): the tuned values are the easy path in a loop of one's own."""
    primal = dict(check_hyperparameters(name, setting="neural")["primal"])
    loss = neural.make_primal_loss(primal.pop("loss"), actor, primal, problem_dims, reduction)
    loss.set_keys(advantage="lagrangian_advantage")
    return loss


def build_tabular_algorithm(
    name: str,
    model: TabularCMDP,
    seeds: Sequence[int],
    max_multiplier: float | torch.Tensor,
    initial_multiplier: float = 1.0,
    **hyperparameters: Any,
) -> TabularParts:
    """Build ``name`` for a batch of ``len(seeds)`` tabular problems.

    Args:
        name: ``"smdpo"``, ``"gda"`` or ``"cbp"``.
        model: the CMDP.
        seeds: one run number per batch entry (it fixes GDA's and CBP's Dirichlet ``π₀``).
        max_multiplier: ``λ_max`` (the reference code: ``2U``).
        initial_multiplier: ``λ₀`` (the reference code: 1; clipped to ``λ_max`` with a warning).
        **hyperparameters: overrides of the Table-1 defaults; batchable ones may be ``[B]`` tensors.
    """
    hp = check_hyperparameters(name, hyperparameters)
    return ALGORITHMS[name].tabular(model, list(seeds), max_multiplier, initial_multiplier, **hp)


__all__ = [
    "ALGORITHMS",
    "Algorithm",
    "AppendToHistory",
    "LinearParts",
    "LinearSMDPOStep",
    "TabularParts",
    "algorithms_with",
    "build_tabular_algorithm",
    "check_hyperparameters",
    "dirichlet_initial_policies",
    "flatten_sections",
    "get_algorithm",
    "nest_sections",
    "neural_hyperparameter_schema",
    "preset_loss",
]
