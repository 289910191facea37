"""CartPole with two constraints, the paper's Table 3 / Figure 3: tile-coded linear policies, LSTDQ and sMDPO, GDA
or CBP, assembled from parts into the one on-policy trainer (docs/reference.md §3–§6).

Each iteration, for every seed at once:

1. a TorchRL ``Collector`` runs ``π_t`` on a ``[B, N]``-batched :class:`~torchrl_cmdp.envs.CartPoleCMDP` with the
   constraint transform: ``N`` whole trajectories per seed from fresh resets;
2. :class:`~torchrl_cmdp.estimators.on_policy.LSTDQTrajectoryEstimator`: the reference code's first episode per
   row, its Monte-Carlo returns ``V̂_r, V̂_c`` (the reported Return, ``CV = b − V̂_c``) and LSTDQ's ``Q̂_r, Q̂_c``;
3. the dual step with ``V̂_c``, then the registry's primal step with ``λ_t`` (docs/reference.md §5).

Every seed has its own random streams (start states, actions, ``θ₀``), so its rows are the same in any batch; a
seed whose policy or estimates stop being finite is isolated (its rows end, the others go on). The trainer's
``state_dict`` holds the whole state, so a resumed run gives the numbers of an uninterrupted one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torchrl.envs import TransformedEnv

from torchrl_cmdp.algorithms import check_hyperparameters, get_algorithm
from torchrl_cmdp.envs.cartpole import CartPoleCMDP
from torchrl_cmdp.estimators.on_policy import LSTDQTrajectoryEstimator
from torchrl_cmdp.modules.linear import make_linear_actor
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier
from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDualTrainer
from torchrl_cmdp.transforms.constraints import cartpole_constraints
from torchrl_cmdp.transforms.tile_coding import TileCoder
from torchrl_cmdp.utils import as_hyperparameter, check_count, check_seeds

#: The reference code hard-codes the dual bound U = 70 for CartPole, so λ ∈ [0, 140] per constraint (docs/reference.md
#: §4).
CARTPOLE_DUAL_BOUND = 70.0

#: The trainer's metrics that make CartPole's rows: ``return``, ``cv_k``, ``lam_k``, ``episode_length``.
CARTPOLE_METRICS = ("discounted_return", "violation", "multiplier", "episode_length")


def cartpole_trainer(
    algorithm: str,
    seeds: Sequence[int],
    trajectories: int = 50,
    hyperparameters: Mapping[str, Any] | None = None,
    *,
    gamma: float = 0.99,
    constraint_form: str = "utility",
    ridge: float = 0.0,
    max_multiplier: float = 2 * CARTPOLE_DUAL_BOUND,
    max_episode_steps: int = 200,
    coder: TileCoder | None = None,
    initial_multiplier: float = 1.0,
) -> OnPolicyPrimalDualTrainer:
    """sMDPO, GDA or CBP with tile-coded linear policies on CartPole, ``B`` seeds batched.

    Args:
        algorithm: ``"smdpo"``, ``"gda"`` or ``"cbp"``.
        seeds: run numbers (they seed the environment, the actions and sMDPO's ``θ₀ ~ N(0, 1)``).
        trajectories: whole trajectories per seed and iteration, ``N`` (the reference code: 50).
        hyperparameters: overrides of the Table-3 defaults (``torchrl_cmdp/conf/hyperparameters``).
        gamma: discount (0.99).
        constraint_form: ``"utility"`` (the reference code's, ``b = [79, 80]``) or ``"cost"`` (indicator costs).
        ridge: LSTDQ's ridge (0: minimum-norm least squares, the reference code).
        max_multiplier: ``λ_max`` (the reference code: 2U = 140).
        max_episode_steps: the horizon (200).
        coder: the tile coder (default: the reference code's 8 tilings × 4 tiles, 4096 features; docs/reference.md §4).
        initial_multiplier: ``λ₀`` (1).
    """
    hp = check_hyperparameters(algorithm, hyperparameters, setting="cartpole")
    seeds = check_seeds(seeds)
    B, N = len(seeds), check_count(trajectories, "trajectories")
    gamma = float(as_hyperparameter(gamma, "gamma", high=1.0))
    transform = cartpole_constraints(form=constraint_form, dtype=torch.float64)
    env = TransformedEnv(
        CartPoleCMDP(batch_size=(B, N), max_episode_steps=max_episode_steps, problem_seeds=seeds), transform
    )
    coder = coder if coder is not None else TileCoder()
    parts = get_algorithm(algorithm).linear(seeds, coder, transform.constraints, gamma, max_multiplier, **hp)
    actor = make_linear_actor(parts.policy, coder, seeds=seeds)  # one random stream per seed
    multiplier = LagrangeMultiplier(
        transform.constraints, parts.rule, max_multiplier, batch_shape=(B,), init=initial_multiplier
    )
    return OnPolicyPrimalDualTrainer(
        env,
        actor,
        LSTDQTrajectoryEstimator(actor, coder, gamma, ridge),
        multiplier,
        parts.primal_step,
        steps_per_env=env.max_episode_steps,
        seeds=seeds,
        multiplier_timing="current",
        reseed=False,
    )
