"""The shared shapes of primal (policy) updates: ``PolicyUpdate`` for the tabular trainer's, ``SampledPrimalUpdate``
for the on-policy trainer's (docs/algorithms.md §protocol)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.keys import KeyedModule


class PolicyUpdate(KeyedModule):
    """One primal step of a primal-dual CMDP method, reading its inputs from a TensorDict.

    Like TorchRL's ``LossModule``, every tensor key is declared in ``_AcceptedKeys`` and can be renamed
    with :meth:`set_keys`. The input TensorDict (batch ``[*B]`` of independent problems) carries, for the
    current policy ``π_t``:

    * ``probs``: ``π_t[*B, S, A]``;
    * ``q_value`` / ``advantage``: the Lagrangian ``Q_L`` / ``A_L`` formed with the current multipliers;
    * ``state_weight``: ``w[*B, S]`` (sMDPO's state weighting).

    ``forward`` updates the policy it holds in place and returns the TensorDict.
    """

    @dataclass
    class _AcceptedKeys:
        probs: NestedKey = "probs"
        q_value: NestedKey = "q_value"
        advantage: NestedKey = "advantage"
        state_weight: NestedKey = "state_weight"

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError


class SampledPrimalUpdate(Protocol):
    """The primal step of the on-policy trainer (docs/algorithms.md §protocol): from one iteration's batch
    ``data`` (``[*P, N, T]``, as collected and annotated by the estimator), the estimator's per-problem output
    ``estimates`` (``[*P]``), the multipliers ``λ [*P, K]`` the step must use and ``dead [*P]`` (problems
    isolated after diverging, whose policy must stay harmless), update the policy in place; return the step's
    diagnostics (losses, ``[*P]`` each; may be empty)."""

    def __call__(
        self, data: TensorDictBase, estimates: TensorDictBase, multiplier: torch.Tensor, dead: torch.Tensor
    ) -> dict[str, torch.Tensor]: ...
