"""Assemble sMDPO, GDA and CBP for tabular CMDPs from a name and hyperparameters (docs/reference.md §5, §6).

Hyperparameters are either **batchable** (floats that may differ per batch entry, e.g. step sizes) or
**structural** (ints, strings, flags that must be shared by a whole batch, e.g. sMDPO's inner steps ``m``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from torchrl_cmdp.conf import hyperparameter_defaults
from torchrl_cmdp.envs.tabular import TabularCMDP, check_discount
from torchrl_cmdp.modules.multipliers import COCOB, LagrangeMultiplier, ProjectedGradientDescent
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.updates import KTPolicyUpdate, NPGPolicyUpdate, PolicyUpdate, TabularSMDPOUpdate, cbp_gradient_bound


def dirichlet_initial_policies(seeds: Sequence[int], n_states: int, n_actions: int) -> torch.Tensor:
    """``π₀ ~ Dirichlet(1, …, 1)`` per state, drawn as the reference code does (docs/reference.md §5.2).

    ``numpy.random.RandomState(seed).dirichlet(np.ones(A), size=S)`` for each seed: the model-based runs then
    follow the reference code's trajectories number for number.
    """
    return torch.stack(
        [torch.from_numpy(np.random.RandomState(int(s)).dirichlet(np.ones(n_actions), size=n_states)) for s in seeds]
    )


@dataclass
class TabularAlgorithm:
    """The pieces of one algorithm for a batch of problems."""

    policy: TabularSoftmaxPolicy
    policy_update: PolicyUpdate
    multiplier: LagrangeMultiplier
    state_weighting: str = "initial"


@dataclass(frozen=True)
class AlgorithmSpec:
    """An algorithm's builder and the names of its hyperparameters; their defaults (the paper's Tables 1 and 2)
    are ``torchrl_cmdp/conf/hyperparameters/gridworld_<name>_<exact|td>.yaml``, which the recipe composes too."""

    name: str
    build: Callable[..., TabularAlgorithm]
    batchable: tuple[str, ...]
    structural: tuple[str, ...] = ()

    def defaults(self, setting: str = "model_based") -> dict[str, Any]:
        """The paper's defaults for ``setting``: ``"model_based"`` (Table 1) or ``"model_free"`` (Table 2)."""
        if setting not in ("model_based", "model_free"):
            raise ValueError(f"setting must be 'model_based' or 'model_free', got {setting!r}.")
        table = hyperparameter_defaults(f"gridworld_{self.name}_{'exact' if setting == 'model_based' else 'td'}")
        if set(table) != {*self.batchable, *self.structural}:
            raise ValueError(
                f"the {self.name} table names {sorted(table)}, the builder {self.batchable + self.structural}."
            )
        return table


def _smdpo(
    model, seeds, max_multiplier, initial_multiplier, *, policy_lr, lambda_lr, eta, inner_steps, state_weighting
):
    policy = TabularSoftmaxPolicy.uniform((len(seeds),), model.n_states, model.n_actions)
    update = TabularSMDPOUpdate(policy, eta=eta, policy_lr=policy_lr, inner_steps=inner_steps)
    rule = ProjectedGradientDescent(lambda_lr)
    return TabularAlgorithm(
        policy, update, _multiplier(model, rule, max_multiplier, initial_multiplier, len(seeds)), state_weighting
    )


def _gda(model, seeds, max_multiplier, initial_multiplier, *, policy_lr, lambda_lr):
    policy = TabularSoftmaxPolicy.from_probs(dirichlet_initial_policies(seeds, model.n_states, model.n_actions))
    update = NPGPolicyUpdate(policy, policy_lr=policy_lr)
    rule = ProjectedGradientDescent(lambda_lr)
    return TabularAlgorithm(policy, update, _multiplier(model, rule, max_multiplier, initial_multiplier, len(seeds)))


def _cbp(model, seeds, max_multiplier, initial_multiplier, *, alpha, faithful_cocob, gradient_bound_gamma):
    policy = TabularSoftmaxPolicy.from_probs(dirichlet_initial_policies(seeds, model.n_states, model.n_actions))
    multiplier = _multiplier(
        model, COCOB(alpha, faithful=faithful_cocob), max_multiplier, initial_multiplier, len(seeds)
    )
    gamma = (
        model.gamma if gradient_bound_gamma is None else check_discount(gradient_bound_gamma, "gradient_bound_gamma")
    )
    update = KTPolicyUpdate(policy, cbp_gradient_bound(multiplier.max_value, gamma))
    return TabularAlgorithm(policy, update, multiplier)


def _multiplier(model, rule, max_multiplier, initial_multiplier, batch):
    return LagrangeMultiplier(model.constraints, rule, max_multiplier, batch_shape=(batch,), init=initial_multiplier)


#: The three tabular algorithms; defaults in ``torchrl_cmdp/conf/hyperparameters``.
ALGORITHMS: dict[str, AlgorithmSpec] = {
    "smdpo": AlgorithmSpec("smdpo", _smdpo, ("policy_lr", "lambda_lr", "eta"), ("inner_steps", "state_weighting")),
    "gda": AlgorithmSpec("gda", _gda, ("policy_lr", "lambda_lr")),
    "cbp": AlgorithmSpec("cbp", _cbp, ("alpha",), ("faithful_cocob", "gradient_bound_gamma")),
}


def algorithm_spec(name: str) -> AlgorithmSpec:
    """Look up an algorithm by name, with a clear error for unknown names."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {sorted(ALGORITHMS)}.")
    return ALGORITHMS[name]


def check_hyperparameters(name: str, hyperparameters: dict[str, Any], setting: str = "model_based") -> dict[str, Any]:
    """Fill in the reference code's defaults for ``setting`` and reject unknown hyperparameter names."""
    defaults = algorithm_spec(name).defaults(setting)
    unknown = set(hyperparameters) - set(defaults)
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) {sorted(unknown)} for algorithm {name!r}; accepted: {sorted(defaults)}."
        )
    return {**defaults, **hyperparameters}


def build_tabular_algorithm(
    name: str,
    model: TabularCMDP,
    seeds: Sequence[int],
    max_multiplier: float | torch.Tensor,
    initial_multiplier: float = 1.0,
    **hyperparameters: Any,
) -> TabularAlgorithm:
    """Build ``name`` for a batch of ``len(seeds)`` problems.

    Args:
        name: ``"smdpo"``, ``"gda"`` or ``"cbp"``.
        model: the CMDP.
        seeds: one run number per batch entry (it fixes GDA's and CBP's Dirichlet ``π₀``).
        max_multiplier: ``λ_max`` (the reference code: ``2U``).
        initial_multiplier: ``λ₀`` (the reference code: 1; clipped to ``λ_max`` with a warning).
        **hyperparameters: overrides of the Table-1 defaults in :data:`ALGORITHMS`; batchable ones may be
            ``[B]`` tensors.
    """
    hp = check_hyperparameters(name, hyperparameters)
    return ALGORITHMS[name].build(model, list(seeds), max_multiplier, initial_multiplier, **hp)
