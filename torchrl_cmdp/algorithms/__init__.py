"""The algorithms as registry entries: sMDPO, GDA and CBP, each building its parts per policy kind
(tabular, linear) for the one primal-dual protocol of the trainers (docs/algorithms.md §registry)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from torchrl_cmdp.algorithms import cbp, gda, smdpo
from torchrl_cmdp.algorithms.base import Algorithm, AppendToHistory, LinearParts, TabularParts
from torchrl_cmdp.algorithms.gda import dirichlet_initial_policies
from torchrl_cmdp.algorithms.smdpo import LinearSMDPOStep
from torchrl_cmdp.envs.tabular import TabularCMDP

#: name → :class:`Algorithm`; defaults in ``torchrl_cmdp/conf/hyperparameters``.
ALGORITHMS: dict[str, Algorithm] = {m.ALGORITHM.name: m.ALGORITHM for m in (smdpo, gda, cbp)}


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
    defaults = get_algorithm(name).defaults(setting)
    unknown = set(hyperparameters or {}) - set(defaults)
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) {sorted(unknown)} for algorithm {name!r}; accepted: {sorted(defaults)}."
        )
    return {**defaults, **(hyperparameters or {})}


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
    "build_tabular_algorithm",
    "check_hyperparameters",
    "dirichlet_initial_policies",
    "get_algorithm",
]
