"""Constraint declarations: the one place where a constraint's threshold and sense live.

A CMDP constraint is either

* a **utility** constraint ``J_c(π) ≥ b`` (the paper's convention, docs/reference.md §1), or
* a **cost** constraint ``J_c(π) ≤ d`` (the usual safe-RL convention).

Everything else in the package (multipliers, losses, metrics, LPs) reads the sign from a
:class:`ConstraintSet` instead of re-deriving it. With the sign ``σ = +1`` for a utility and ``σ = −1`` for a
cost, every constraint reads ``σ·(J − threshold) ≥ 0``, and

* ``slack(J)     = σ·(J − threshold)``   (≥ 0 when satisfied),
* ``violation(J) = −slack(J)``           (the reference code's CV: ``b − J_c`` for a utility, ``J_c − d`` for a cost),
* ``lagrangian(x_r, x_c, λ) = x_r + Σ_i λ_i σ_i x_{c,i}`` for values, Q-values or advantages (docs/reference.md §1).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import torch

Sense = Literal["utility", "cost"]
_SENSES = ("utility", "cost")


@dataclass(frozen=True)
class Constraint:
    """One constraint: its name, its threshold and its sense.

    Args:
        threshold: ``b`` for a utility (``J ≥ b``) or ``d`` for a cost (``J ≤ d``).
        sense: ``"utility"`` or ``"cost"``.
        name: a label used in logs and error messages.
    """

    threshold: float
    sense: Sense = "utility"
    name: str = "constraint"

    def __post_init__(self) -> None:
        if self.sense not in _SENSES:
            raise ValueError(f"Constraint {self.name!r}: sense must be one of {_SENSES}, got {self.sense!r}.")
        if not math.isfinite(float(self.threshold)):
            raise ValueError(f"Constraint {self.name!r}: threshold must be finite, got {self.threshold!r}.")

    @property
    def sign(self) -> float:
        """``σ = +1`` for a utility constraint, ``−1`` for a cost constraint."""
        return 1.0 if self.sense == "utility" else -1.0

    def as_cost(self) -> Constraint:
        """The same constraint written as a cost: ``cost = −c``, ``d = −b`` (docs/reference.md §1)."""
        if self.sense == "cost":
            return self
        return Constraint(-self.threshold, "cost", self.name)


class ConstraintSet(Sequence[Constraint]):
    """An ordered, immutable set of constraints, matching the last dimension of a ``cost`` tensor."""

    def __init__(self, constraints: Iterable[Constraint]) -> None:
        self._constraints = tuple(constraints)
        self._cache: dict[tuple, torch.Tensor] = {}
        if not self._constraints:
            raise ValueError("ConstraintSet needs at least one constraint.")

    def __getitem__(self, index):  # type: ignore[override]
        return self._constraints[index]

    def __len__(self) -> int:
        return len(self._constraints)

    def __repr__(self) -> str:
        return f"ConstraintSet({list(self._constraints)!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ConstraintSet) and self._constraints == other._constraints

    def __hash__(self) -> int:
        return hash(self._constraints)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self._constraints]

    def thresholds(self, like: torch.Tensor | None = None) -> torch.Tensor:
        """Thresholds as a ``[K]`` tensor (dtype/device of ``like`` if given, else float64). Do not modify it."""
        return self._tensor("thresholds", like)

    def signs(self, like: torch.Tensor | None = None) -> torch.Tensor:
        """Signs ``σ`` as a ``[K]`` tensor: +1 utility, −1 cost. Do not modify it."""
        return self._tensor("signs", like)

    def _tensor(self, what: str, like: torch.Tensor | None) -> torch.Tensor:
        dtype, device = (torch.float64, None) if like is None else (like.dtype, like.device)
        key = (what, dtype, device)
        if key not in self._cache:  # the set is immutable, so the tensors can be built once per dtype/device
            values = [c.threshold if what == "thresholds" else c.sign for c in self._constraints]
            self._cache[key] = torch.tensor(values, dtype=dtype, device=device)
        return self._cache[key]

    def slack(self, values: torch.Tensor) -> torch.Tensor:
        """``σ·(J − threshold)`` over the last dim (``[..., K]``); non-negative when satisfied."""
        self._check_last_dim(values, "values")
        return self.signs(values) * (values - self.thresholds(values))

    def violation(self, values: torch.Tensor) -> torch.Tensor:
        """The reference code's constraint violation CV (docs/reference.md §1): ``b − J`` (utility) / ``J − d``
        (cost); > 0 violated."""
        return -self.slack(values)

    def lagrangian(
        self, reward_term: torch.Tensor, constraint_terms: torch.Tensor, multipliers: torch.Tensor
    ) -> torch.Tensor:
        """``x_r + Σ_i λ_i σ_i x_{c,i}`` (docs/reference.md §1) for values, Q-values or advantages.

        Args:
            reward_term: ``[..., *E]``.
            constraint_terms: ``[..., *E, K]``.
            multipliers: ``[..., K]`` (broadcast over the event dims ``E``).
        """
        self._check_last_dim(constraint_terms, "constraint_terms")
        n_event = constraint_terms.ndim - multipliers.ndim
        lam = multipliers.reshape(*multipliers.shape[:-1], *([1] * n_event), multipliers.shape[-1])
        return reward_term + (lam * self.signs(constraint_terms) * constraint_terms).sum(-1)

    def as_cost(self) -> ConstraintSet:
        return ConstraintSet(c.as_cost() for c in self._constraints)

    def _check_last_dim(self, x: torch.Tensor, name: str) -> None:
        if x.shape[-1:] != (len(self),):
            raise ValueError(f"{name} must end in the {len(self)} constraints, got shape {tuple(x.shape)}.")
