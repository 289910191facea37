"""The one contract between a loss and a trust-region optimiser (docs/algorithms.md §GDA, §CPO).

A trust-region step (:class:`~torchrl_cmdp.optim.NaturalGradient`, :class:`~torchrl_cmdp.optim.CPOStep`) computes
its own gradients and evaluates the loss and the KL several times (the gradient, the Fisher-vector products, every
line-search trial), so it takes closures, bundled in one :class:`TrustRegionProblem` — the shape of
``torch.optim.Optimizer.step(closure)`` with the closures a trust region needs. A loss that can be stepped this way
is a :class:`TrustRegionLoss`: it makes the problem of a batch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import torch

Closure = Callable[[], torch.Tensor]


@dataclass
class TrustRegionProblem:
    """What one trust-region step needs, per seed (``[*P]`` each; a scalar for one problem).

    Attributes:
        loss: the loss to minimise (``−surrogate``).
        kl: the mean ``KL(π_old ‖ π_θ)`` from the policy before the step (fixed beforehand without gradients).
        fisher_kl: the KL whose Hessian gives the Fisher-vector products (``None``: ``kl``).
        cost: the per-step linearised costs ``mean_i r_i(θ) Ā_{c,k,i}`` (``[*P, K]``; a cost-constrained step's).
        violation: ``Ĉ − d`` (``[*P, K]``; a cost-constrained step's).
        episode_length: the mean length of the episodes that ended in the batch (``[*P]``, NaN where none did).
        steps: the steps per env of the batch.

    Each closure builds a new graph from the parameters as they are when it is called.
    """

    loss: Closure
    kl: Closure
    fisher_kl: Closure | None = None
    cost: Closure | None = None
    violation: torch.Tensor | None = None
    episode_length: torch.Tensor | None = None
    steps: int | None = None

    @property
    def fisher(self) -> Closure:
        return self.kl if self.fisher_kl is None else self.fisher_kl


@runtime_checkable
class TrustRegionLoss(Protocol):
    """A loss a trust-region optimiser can step: it gives the policy's distribution and KL on a batch
    (:class:`~torchrl_cmdp.objectives.LagrangianPGLoss`)."""

    def trust_region_problem(
        self, batch: object, fisher_subsample: int = 1, cost_values: torch.Tensor | None = None
    ) -> TrustRegionProblem: ...
