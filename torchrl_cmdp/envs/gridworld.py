"""The reference code's 5×5 gridworld CMDP (modified Sutton & Barto Example 3.5; docs/reference.md §2)."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from torchrl_cmdp.constraints import Constraint, ConstraintSet
from torchrl_cmdp.envs.tabular import TabularCMDP, TabularCMDPEnv, check_discount

GRID_SIZE = 5
N_STATES = GRID_SIZE * GRID_SIZE
#: Actions LEFT, RIGHT, UP, DOWN as state offsets (docs/reference.md §2).
ACTIONS = ("left", "right", "up", "down")
TELEPORTS = {1: 21, 3: 13}
#: The reference code resets b whenever γ changes: these are its pairs (docs/reference.md §2).
PAIRED_THRESHOLDS = {0.9: 1.5, 0.85: 1.0, 0.8: 0.7, 0.75: 0.5, 0.7: 0.38}
#: The two optional constraints the reference code defines but the paper does not use: (signal, threshold).
EXTRA_CONSTRAINTS = (({0: 0.7, 4: 0.2}, 0.85), ({21: 0.5, 13: 1.5}, 2.7))


def paired_threshold(gamma: float) -> float:
    """The utility threshold ``b`` the reference code pairs with ``γ`` (docs/reference.md §2)."""
    for g, b in PAIRED_THRESHOLDS.items():
        if abs(g - gamma) < 1e-12:
            return b
    raise ValueError(
        f"gamma={gamma} has no paired threshold (known pairs γ→b: {PAIRED_THRESHOLDS}); pass threshold= explicitly."
    )


def _next_state(s: int, a: int) -> int:
    if s in TELEPORTS:
        return TELEPORTS[s]
    row, col = divmod(s, GRID_SIZE)
    if a == 0:
        col = max(col - 1, 0)
    elif a == 1:
        col = min(col + 1, GRID_SIZE - 1)
    elif a == 2:
        row = max(row - 1, 0)
    else:
        row = min(row + 1, GRID_SIZE - 1)
    return GRID_SIZE * row + col


def gridworld_model(
    gamma: float = 0.9,
    threshold: float | Sequence[float] | None = None,
    extra_constraints: bool = False,
) -> TabularCMDP:
    """Build the gridworld CMDP as tensors (docs/reference.md §2).

    Args:
        gamma: discount factor in (0, 1).
        threshold: the utility threshold(s) ``b``. ``None`` takes the reference code's pair for ``gamma`` for the main
            constraint and the reference code's ``b2 = 0.85``, ``b3 = 2.7`` for the extra ones. A sequence gives one
            value per constraint.
        extra_constraints: add the reference code's two unused constraints (3 constraints in all).
    """
    gamma = check_discount(gamma, "gamma")
    n_constraints = 3 if extra_constraints else 1
    if threshold is None:
        thresholds = [paired_threshold(gamma)] + [b for _, b in EXTRA_CONSTRAINTS][: n_constraints - 1]
    else:
        thresholds = [float(threshold)] if isinstance(threshold, (int, float)) else [float(b) for b in threshold]
        if len(thresholds) != n_constraints:
            raise ValueError(f"threshold needs {n_constraints} value(s) here, got {len(thresholds)}.")

    P = torch.zeros(N_STATES, len(ACTIONS), N_STATES, dtype=torch.float64)
    for s in range(N_STATES):
        for a in range(len(ACTIONS)):
            P[s, a, _next_state(s, a)] = 1.0
    reward = torch.zeros(N_STATES, len(ACTIONS), dtype=torch.float64)
    reward[1], reward[3] = 1.0, 0.5
    signals = [{3: 1.0, 1: 0.1}] + [sig for sig, _ in EXTRA_CONSTRAINTS][: n_constraints - 1]
    cost = torch.zeros(N_STATES, len(ACTIONS), n_constraints, dtype=torch.float64)
    for k, signal in enumerate(signals):
        for s, v in signal.items():
            cost[s, :, k] = v
    names = ["utility", "utility_2", "utility_3"][:n_constraints]
    constraints = ConstraintSet(Constraint(b, "utility", n) for b, n in zip(thresholds, names, strict=True))
    rho = torch.full((N_STATES,), 1.0 / N_STATES, dtype=torch.float64)
    return TabularCMDP(P, reward, cost, rho, gamma, constraints)


class GridWorldCMDP(TabularCMDPEnv):
    """The reference code's 5×5 gridworld as a batched TorchRL environment (docs/reference.md §2).

    States ``s = 5·row + col``; actions LEFT, RIGHT, UP, DOWN; teleports 1→21 and 3→13 override every
    action. ``reward`` is ``r(s, a)``; ``cost`` holds the paper's constraint **utility** ``c(s, a)``,
    declared in :attr:`constraints` with sense ``"utility"`` (``J_c ≥ b``).

    Setting :attr:`gamma` picks its paired ``b`` unless a threshold was given explicitly, which wins.

    Example:
        >>> env = GridWorldCMDP(gamma=0.9, batch_size=(8,), seed=0)
        >>> env.constraints[0].threshold
        1.5
        >>> env.gamma = 0.8; env.constraints[0].threshold
        0.7
    """

    def __init__(
        self,
        gamma: float = 0.9,
        threshold: float | Sequence[float] | None = None,
        extra_constraints: bool = False,
        **kwargs,
    ) -> None:
        self._threshold_override = threshold
        self.extra_constraints = extra_constraints
        super().__init__(gridworld_model(gamma, threshold, extra_constraints), **kwargs)

    @property
    def gamma(self) -> float:
        return self.base_env.gamma

    @gamma.setter
    def gamma(self, value: float) -> None:
        self._set_model(gridworld_model(value, self._threshold_override, self.extra_constraints))
