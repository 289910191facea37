"""What an algorithm is here: builders of its parts per policy kind, and the names of its hyperparameters
(docs/algorithms.md §registry; the defaults are the paper's tables, ``torchrl_cmdp/conf/hyperparameters``).

A trainer runs one primal-dual protocol — estimator → dual step → Lagrangian advantage → primal update — and
asks the algorithm only for the parts: the policy, the primal update and the multiplier's dual rule.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_cmdp.conf import hyperparameter_defaults
from torchrl_cmdp.modules.linear import LinearSoftmaxPolicy, ReplayedPolicy
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier, MultiplierUpdateRule
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.updates import PolicyUpdate
from torchrl_cmdp.updates.base import SampledPrimalUpdate

#: The settings whose defaults the paper gives: Table 1, Table 2, Table 3.
SETTINGS = {"model_based": "gridworld_{}_exact", "model_free": "gridworld_{}_td", "cartpole": "cartpole_{}"}


@dataclass
class TabularParts:
    """An algorithm's parts for a batch of tabular problems."""

    policy: TabularSoftmaxPolicy
    policy_update: PolicyUpdate
    multiplier: LagrangeMultiplier
    state_weighting: str = "initial"


@dataclass
class LinearParts:
    """An algorithm's parts for a batch of linear-policy problems (CartPole)."""

    policy: LinearSoftmaxPolicy | ReplayedPolicy
    primal_step: SampledPrimalUpdate
    rule: MultiplierUpdateRule


class AppendToHistory:
    """The primal step of a policy defined by its history (GDA's NPG and CBP's KT on linear features): append
    ``(Q̂-weights, λ_t)``; the policy replays it (docs/reference.md §5.2)."""

    def __init__(self, policy: ReplayedPolicy) -> None:
        self.policy = policy

    def __call__(
        self, data: TensorDictBase, estimates: TensorDictBase, multiplier: torch.Tensor, dead: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        self.policy.append_(estimates["weights"], multiplier)  # a dead problem's weights are zero: it stays put
        return {}


@dataclass(frozen=True)
class Algorithm:
    """One primal-dual algorithm: its part builders per policy kind and its hyperparameters' names.

    ``batchable`` hyperparameters may differ per batch entry (tensors); ``structural`` ones are shared by a batch.
    ``tabular(model, seeds, max_multiplier, initial_multiplier, **hp)`` and
    ``linear(seeds, coder, constraints, gamma, max_multiplier, **hp)`` build the parts.
    """

    name: str
    tabular: Callable[..., TabularParts]
    linear: Callable[..., LinearParts]
    batchable: tuple[str, ...]
    structural: tuple[str, ...] = ()

    def defaults(self, setting: str = "model_based") -> dict[str, Any]:
        """The paper's defaults for ``setting``: ``"model_based"`` (Table 1), ``"model_free"`` (Table 2) or
        ``"cartpole"`` (Table 3)."""
        if setting not in SETTINGS:
            raise ValueError(f"setting must be one of {sorted(SETTINGS)}, got {setting!r}.")
        table = hyperparameter_defaults(SETTINGS[setting].format(self.name))
        builder = self.linear if setting == "cartpole" else self.tabular
        accepted = [n for n, p in inspect.signature(builder).parameters.items() if p.kind is p.KEYWORD_ONLY]
        if set(table) != set(accepted):
            raise ValueError(f"the {self.name} {setting} table names {sorted(table)}, its builder {accepted}.")
        return table
