"""What an algorithm is here: builders of its parts per policy kind, and the names of its hyperparameters
(docs/algorithms.md §registry; the defaults are the paper's tables, ``torchrl_cmdp/conf/hyperparameters``).

A trainer runs one primal-dual protocol — estimator → dual step → Lagrangian advantage → primal update — and
asks the algorithm only for the parts: the policy, the primal update and the multiplier's dual rule.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.conf import hyperparameter_defaults
from torchrl_cmdp.keys import Keyed
from torchrl_cmdp.modules.linear import LinearSoftmaxPolicy, ReplayedPolicy
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier, MultiplierUpdateRule
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.updates.base import PolicyUpdate, PrimalStep, SampledStepKeys, sampled_step_inputs

#: The settings and their tables of defaults: the paper's Table 1, Table 2, Table 3, and the neural presets.
SETTINGS = {
    "model_based": "gridworld_{}_exact",
    "model_free": "gridworld_{}_td",
    "cartpole": "cartpole_{}",
    "neural": "neural_{}",
}
#: The policy kind each setting builds.
SETTING_KINDS = {"model_based": "tabular", "model_free": "tabular", "cartpole": "linear", "neural": "neural"}
KINDS = ("tabular", "linear", "neural")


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
    primal_step: PrimalStep
    rule: MultiplierUpdateRule


class AppendToHistory(Keyed):
    """The primal step of a policy defined by its history (GDA's NPG and CBP's KT on linear features): append
    ``(Q̂-weights, λ_t)``; the policy replays it (docs/reference.md §5.2). Reads the estimates' ``weights``."""

    @dataclass
    class _AcceptedKeys(SampledStepKeys):
        weights: NestedKey = "weights"

    def __init__(self, policy: ReplayedPolicy) -> None:
        super().__init__()
        self.policy = policy

    def __call__(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        _, estimates, multiplier, _ = sampled_step_inputs(self, tensordict)
        # a dead problem's weights are zero: it stays put
        self.policy.append_(estimates[self.tensor_keys.weights], multiplier)
        return {}


def section(values: Mapping[str, Any], name: str, *keys: str) -> tuple[Any, ...]:
    """The entries ``keys`` of the configuration section ``name`` (e.g. ``dual: {lr: 0.01}``), in order; a missing
    or unknown entry is an error naming the section and what it takes."""
    if not isinstance(values, Mapping) or set(values) != set(keys):
        got = sorted(values) if isinstance(values, Mapping) else values
        raise ValueError(f"{name} takes exactly {sorted(keys)} here, got {got!r}.")
    return tuple(values[k] for k in keys)


def step_sizes(actor_optimizer: Mapping[str, Any], dual: Mapping[str, Any]) -> tuple[Any, Any]:
    """``(α_π, α_λ)`` from the sections ``actor_optimizer: {lr}`` and ``dual: {lr}`` of a step-size algorithm
    (sMDPO, GDA; tabular and linear)."""
    (policy_lr,), (lambda_lr,) = section(actor_optimizer, "actor_optimizer", "lr"), section(dual, "dual", "lr")
    return policy_lr, lambda_lr


def nest_sections(flat: Mapping[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`flatten_sections`."""
    nested: dict[str, Any] = {}
    for name, value in flat.items():
        *path, leaf = name.split(".")
        node = nested
        for part in path:
            node = node.setdefault(part, {})
        node[leaf] = value
    return nested


class NoFormError(ValueError):
    """The algorithm has no builder for a policy kind (e.g. PPO-Lagrangian has no tabular form)."""

    def __init__(self, name: str, kind: str) -> None:
        super().__init__(f"algorithm {name!r} has no {kind} form.")
        self.kind = kind


@dataclass(frozen=True)
class Algorithm:
    """One primal-dual algorithm: its part builders per policy kind and its hyperparameters' names.

    ``tabular(model, seeds, max_multiplier, initial_multiplier, **hp)``,
    ``linear(seeds, coder, constraints, gamma, max_multiplier, **hp)`` and ``neural(actor, critic_loss,
    critic_optimizer, constraints, problem_shape, samples_per_problem, device, **hp)`` build the parts; a kind the
    algorithm has no form for is ``None``. ``batchable`` tabular hyperparameters may differ per batch entry
    (tensors); ``structural`` ones are shared by a batch.
    """

    name: str
    tabular: Callable[..., TabularParts] | None = None
    linear: Callable[..., LinearParts] | None = None
    neural: Callable[..., Any] | None = None
    batchable: tuple[str, ...] = ()
    structural: tuple[str, ...] = ()

    def builder(self, kind: str) -> Callable[..., Any]:
        """The builder for policy ``kind`` (``"tabular"``, ``"linear"`` or ``"neural"``), with a clear error if the
        algorithm has none."""
        if kind not in KINDS:
            raise ValueError(f"policy kind must be one of {list(KINDS)}, got {kind!r}.")
        built = getattr(self, kind)
        if built is None:
            raise NoFormError(self.name, kind)
        return built

    def defaults(self, setting: str = "model_based") -> dict[str, Any]:
        """The defaults for ``setting``: ``"model_based"`` (Table 1), ``"model_free"`` (Table 2), ``"cartpole"``
        (Table 3) or ``"neural"`` (the preset), checked against the keyword arguments of the builder they feed."""
        if setting not in SETTINGS:
            raise ValueError(f"setting must be one of {sorted(SETTINGS)}, got {setting!r}.")
        builder = self.builder(SETTING_KINDS[setting])
        table = hyperparameter_defaults(SETTINGS[setting].format(self.name))
        accepted = [n for n, p in inspect.signature(builder).parameters.items() if p.kind is p.KEYWORD_ONLY]
        if set(table) != set(accepted):
            raise ValueError(f"the {self.name} {setting} table names {sorted(table)}, its builder {accepted}.")
        return table
