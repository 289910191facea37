"""CBP: coin-betting primal-dual (Jain et al. 2022): KT betting on the policy, COCOB on λ
(docs/reference.md §5.3)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from torchrl_cmdp.algorithms.base import Algorithm, AppendToHistory, LinearParts, TabularParts, section
from torchrl_cmdp.algorithms.gda import dirichlet_initial_policies
from torchrl_cmdp.algorithms.neural import neural
from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.envs.tabular import TabularCMDP, check_discount
from torchrl_cmdp.modules.linear import ReplayedPolicy
from torchrl_cmdp.modules.multipliers import COCOB, LagrangeMultiplier
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.transforms.tile_coding import TileCoder
from torchrl_cmdp.updates import KTPolicyUpdate, cbp_gradient_bound


def tabular(
    model: TabularCMDP,
    seeds: Sequence[int],
    max_multiplier,
    initial_multiplier: float,
    *,
    dual: Mapping[str, Any],
    gradient_bound_gamma: float | None,
) -> TabularParts:
    """Dirichlet ``π₀`` (GDA's); KT with ``G_max`` from ``λ_max`` and γ (the reference code: 0.9 whatever the
    env's, ``gradient_bound_gamma=None``: the env's); COCOB on λ with ``dual.alpha``, ``dual.faithful``
    (docs/reference.md §5.3)."""
    alpha, faithful_cocob = section(dual, "dual", "alpha", "faithful")
    policy = TabularSoftmaxPolicy.from_probs(dirichlet_initial_policies(seeds, model.n_states, model.n_actions))
    rule = COCOB(alpha, faithful=faithful_cocob)
    multiplier = LagrangeMultiplier(
        model.constraints, rule, max_multiplier, (len(seeds),), initial_multiplier=initial_multiplier
    )
    gamma = (
        model.gamma if gradient_bound_gamma is None else check_discount(gradient_bound_gamma, "gradient_bound_gamma")
    )
    return TabularParts(policy, KTPolicyUpdate(policy, cbp_gradient_bound(multiplier.max_value, gamma)), multiplier)


def linear(
    seeds: Sequence[int],
    coder: TileCoder,
    constraints: ConstraintSet,
    gamma: float,
    max_multiplier: float,
    *,
    dual: Mapping[str, Any],
    entropy: float,
) -> LinearParts:
    """KT betting on linear features with entropy ``τ`` as a replayed history, COCOB on λ with ``dual.alpha``,
    ``dual.faithful`` (docs/reference.md §5.3)."""
    alpha, faithful_cocob = section(dual, "dual", "alpha", "faithful")
    bound = cbp_gradient_bound(torch.full((len(constraints),), float(max_multiplier)), gamma, entropy)
    policy = ReplayedPolicy(
        len(seeds), coder.n_features, coder.n_actions, constraints, "kt", gradient_bound=bound, entropy=entropy
    )
    return LinearParts(policy, AppendToHistory(policy), COCOB(alpha, faithful=faithful_cocob))


ALGORITHM = Algorithm(
    "cbp", tabular, linear, neural, batchable=("dual.alpha",), structural=("dual.faithful", "gradient_bound_gamma")
)
