"""The trust-region alternative to the epochs: one natural-gradient (or CPO) step on the whole batch
(docs/algorithms.md §GDA, §CPO)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.keys import Keyed
from torchrl_cmdp.optim.natural_gradient import NaturalGradient
from torchrl_cmdp.optim.per_seed import frozen
from torchrl_cmdp.optim.trust_region import TrustRegionLoss


class TrustRegionStep(Keyed):
    """One step of a trust-region optimiser on the batch ``[*P, M]``, each seed its own trust region.

    It makes the loss's :class:`~torchrl_cmdp.optim.trust_region.TrustRegionProblem` of the batch — the surrogate
    and the KL from the policy before the step — with what a cost-constrained step (CPO) also reads: the centred
    cost advantages as costs (``−σ_k Ā_{c,k}``: a utility's advantage counts against it), their per-step
    linearisation ``mean_i r_i(θ) (−σ_k) Ā_{c,k,i}``, the violations ``Ĉ − d`` of the estimates and their mean
    episode length. :class:`~torchrl_cmdp.optim.NaturalGradient` reads the surrogate and the KL only. Seeds not
    ``healthy`` keep their parameters (:func:`~torchrl_cmdp.optim.per_seed.frozen`).

    Args:
        loss: a :class:`~torchrl_cmdp.optim.trust_region.TrustRegionLoss` (``reduction="mean"``).
        optimizer: the trust-region optimiser on the actor's parameters.
        constraints: the declared constraints.
        problem_dims: the number of leading seed dims of the batch.
    """

    @dataclass
    class _AcceptedKeys:
        cost_advantage: NestedKey = "cost_advantage"
        cost_estimate: NestedKey = "cost_estimate"
        episode_length: NestedKey = "episode_length"

    def __init__(
        self, loss: TrustRegionLoss, optimizer: NaturalGradient, constraints: ConstraintSet, problem_dims: int = 1
    ) -> None:
        super().__init__()
        self.loss, self.optimizer, self.constraints, self.problem_dims = loss, optimizer, constraints, problem_dims

    def step(
        self, batch: TensorDictBase, estimates: TensorDictBase, steps: int, healthy: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """The step on ``batch [*P, M]`` (``steps``: the steps per env it was collected with); returns per seed
        ``kl_approx`` (after the step), ``step_fraction``, ``step_accepted`` and, for CPO, ``recovery_step``."""
        keys, n = self.tensor_keys, self.problem_dims
        cost_adv = batch.get(keys.cost_advantage)
        cost_adv = cost_adv - cost_adv.mean(tuple(range(n, cost_adv.ndim - 1)), keepdim=True)
        cost_like = cost_adv * -self.constraints.signs(cost_adv)
        problem = self.loss.trust_region_problem(batch, self.optimizer.fisher_subsample, cost_like)  # Fv: k-th samples
        problem.violation = self.constraints.violation(estimates.get(keys.cost_estimate).to(cost_adv))
        problem.episode_length, problem.steps = estimates.get(keys.episode_length), steps
        with frozen(self.optimizer, ~healthy):
            result = self.optimizer.step(problem)
        out = {
            "kl_approx": result["kl"].double(),
            "step_fraction": result["step_fraction"].double(),
            "step_accepted": result["accepted"].long(),
        }
        if "recovery" in result:
            out["recovery_step"] = result["recovery"].long()
        return out
