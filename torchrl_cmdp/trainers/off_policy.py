"""The primal-dual protocol of an off-policy method (docs/off_policy.md §protocol): the on-policy trainer's stages —
per-iteration seeding, collection, episode estimates, the dual step, isolation of a diverged seed, exact state —
with a primal update that keeps a replay buffer (:class:`~torchrl_cmdp.updates.off_policy.ReplayUpdate`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDual
from torchrl_cmdp.updates.off_policy import ReplayUpdate
from torchrl_cmdp.utils import check_count

#: what the dual step reads (``algorithm.dual_signal``)
DUAL_SIGNALS = ("episode_cost", "q_cost")
#: how often λ steps (``algorithm.dual_steps``)
DUAL_STEPS = ("per_update", "per_iteration")


class OffPolicyPrimalDual(OnPolicyPrimalDual):
    """:class:`~torchrl_cmdp.trainers.on_policy.OnPolicyPrimalDual`'s stages; ``primal_update`` is a
    :class:`~torchrl_cmdp.updates.off_policy.ReplayUpdate`, whose state (the buffer's contents included) is part of
    :meth:`state_dict`, so a resumed run samples what the uninterrupted one would."""

    primal_update: ReplayUpdate


@dataclass(frozen=True)
class OffPolicySchedule:
    """When an off-policy run updates and how λ steps (docs/off_policy.md §schedule).

    Attributes:
        updates: gradient steps per iteration (``utd_ratio`` × steps per seed).
        warmup_iterations: the first iterations act uniformly and do not update (``init_random_frames``).
        dual_signal: ``episode_cost`` (``Ĉ``: the windowed episode cost, OmniSafe's) or ``q_cost`` (the mean
            ``Q_c(s, π(s))`` of the iteration's samples in episode units, ``× T(1 − γ_c)/(1 − γ_c^T)``, FSRL's form).
        dual_steps: ``per_update`` (λ steps after every gradient step on the iteration's ``Ĉ``, OmniSafe's) or
            ``per_iteration`` (one step).
        q_cost_scale: ``T(1 − γ_c)/(1 − γ_c^T)`` with ``T`` the steps per episode.
    """

    updates: int
    warmup_iterations: int
    dual_signal: str
    dual_steps: str
    q_cost_scale: float

    def __post_init__(self) -> None:
        check_count(self.updates, "updates per iteration")
        check_count(self.warmup_iterations, "warm-up iterations", minimum=0)
        if self.dual_signal not in DUAL_SIGNALS:
            raise ValueError(f"algorithm.dual_signal must be one of {list(DUAL_SIGNALS)}, got {self.dual_signal!r}.")
        if self.dual_steps not in DUAL_STEPS:
            raise ValueError(f"algorithm.dual_steps must be one of {list(DUAL_STEPS)}, got {self.dual_steps!r}.")

    @property
    def chunks(self) -> list[int]:
        """The gradient steps between two dual steps, for one iteration."""
        return [1] * self.updates if self.dual_steps == "per_update" else [self.updates]

    def cost_signal(self, cost_hat: torch.Tensor, latest: dict[str, torch.Tensor]) -> torch.Tensor | None:
        """What the dual step reads: ``Ĉ``, or the scaled mean ``Q_c`` of the latest actor step (``None`` before
        the first: no dual step then)."""
        if self.dual_signal == "episode_cost":
            return cost_hat
        latest_q = latest.get("cost_action_value")
        return None if latest_q is None else latest_q * self.q_cost_scale


def q_cost_scale(cost_gamma: float, episode_steps: int) -> float:
    """``T(1 − γ)/(1 − γ^T)``: a discounted per-state cost value in the units of an episode's sum of ``T`` steps."""
    if cost_gamma >= 1.0:
        return 1.0
    return episode_steps * (1 - cost_gamma) / (1 - math.pow(cost_gamma, episode_steps))
