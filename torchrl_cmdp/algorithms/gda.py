"""GDA: natural policy gradient primal-dual (Ding et al. 2020), projected gradient descent on λ
(docs/reference.md §5.2)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from torchrl_cmdp.algorithms.base import Algorithm, AppendToHistory, LinearParts, TabularParts, step_sizes
from torchrl_cmdp.algorithms.neural import neural
from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.modules.linear import ReplayedPolicy
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier, ProjectedGradientDescent
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.transforms.tile_coding import TileCoder
from torchrl_cmdp.updates import NPGPolicyUpdate


def dirichlet_initial_policies(seeds: Sequence[int], n_states: int, n_actions: int) -> torch.Tensor:
    """``π₀ ~ Dirichlet(1, …, 1)`` per state, drawn as the reference code does (docs/reference.md §5.2).

    ``numpy.random.RandomState(seed).dirichlet(np.ones(A), size=S)`` for each seed: the model-based runs then
    follow the reference code's trajectories number for number. (CBP starts from the same ``π₀``.)
    """
    return torch.stack(
        [torch.from_numpy(np.random.RandomState(int(s)).dirichlet(np.ones(n_actions), size=n_states)) for s in seeds]
    )


def tabular(
    model: TabularCMDP,
    seeds: Sequence[int],
    max_multiplier,
    initial_multiplier: float,
    *,
    actor_optimizer: Mapping[str, Any],
    dual: Mapping[str, Any],
) -> TabularParts:
    """Dirichlet ``π₀``; the NPG step of size ``actor_optimizer.lr`` (α_π) on the softmax logits, projected gradient
    descent on λ of step ``dual.lr`` (α_λ) (docs/reference.md §5.2)."""
    policy_lr, lambda_lr = step_sizes(actor_optimizer, dual)
    policy = TabularSoftmaxPolicy.from_probs(dirichlet_initial_policies(seeds, model.n_states, model.n_actions))
    multiplier = LagrangeMultiplier(
        model.constraints,
        ProjectedGradientDescent(lambda_lr),
        max_multiplier,
        (len(seeds),),
        initial_multiplier=initial_multiplier,
    )
    return TabularParts(policy, NPGPolicyUpdate(policy, lr=policy_lr), multiplier)


def linear(
    seeds: Sequence[int],
    coder: TileCoder,
    constraints: ConstraintSet,
    gamma: float,
    max_multiplier: float,
    *,
    actor_optimizer: Mapping[str, Any],
    dual: Mapping[str, Any],
    entropy: float,
) -> LinearParts:
    """The NPG recursion (step ``actor_optimizer.lr``) on linear features with entropy ``τ``, as a replayed history;
    projected GD on λ of step ``dual.lr`` (docs/reference.md §5.2)."""
    policy_lr, lambda_lr = step_sizes(actor_optimizer, dual)
    policy = ReplayedPolicy(
        len(seeds), coder.n_features, coder.n_actions, constraints, "npg", lr=policy_lr, entropy=entropy
    )
    return LinearParts(policy, AppendToHistory(policy), ProjectedGradientDescent(lambda_lr))


ALGORITHM = Algorithm("gda", tabular, linear, neural, batchable=("actor_optimizer.lr", "dual.lr"))
