"""The one primal-step interface (:class:`PrimalStep`: a TensorDict in, diagnostics out) and its two input layouts:
the tabular trainer's (:class:`PolicyUpdate`) and the on-policy trainer's (:class:`SampledStepKeys`)
(docs/algorithms.md §protocol)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.keys import Keyed, KeyedModule


class PolicyUpdate(KeyedModule):
    """One primal step of a primal-dual CMDP method, reading its inputs from a TensorDict.

    Like TorchRL's ``LossModule``, every tensor key is declared in ``_AcceptedKeys`` and can be renamed
    with :meth:`set_keys`. The input TensorDict (batch ``[*B]`` of independent problems) carries, for the
    current policy ``π_t``:

    * ``probs``: ``π_t[*B, S, A]``;
    * ``q_value`` / ``advantage``: the Lagrangian ``Q_L`` / ``A_L`` formed with the current multipliers;
    * ``state_weight``: ``w[*B, S]`` (sMDPO's state weighting).

    ``forward`` updates the policy it holds in place and returns its diagnostics (none: ``{}``).
    """

    @dataclass
    class _AcceptedKeys:
        probs: NestedKey = "probs"
        q_value: NestedKey = "q_value"
        advantage: NestedKey = "advantage"
        state_weight: NestedKey = "state_weight"

    def forward(self, tensordict: TensorDictBase) -> Mapping[str, torch.Tensor]:
        raise NotImplementedError


@dataclass
class SampledStepKeys:
    """The keys of the on-policy trainer's primal-step input (docs/algorithms.md §protocol), batch ``[*P]``:
    ``batch`` the iteration's collected data ``[*P, N, T]`` (annotated by the estimator), ``estimates`` the
    estimator's per-problem output, ``lagrange_multiplier`` the ``λ [*P, K]`` the step must use and ``dead`` the
    problems isolated after diverging (whose policy must stay harmless). A step's ``_AcceptedKeys`` derive from
    it."""

    batch: NestedKey = "batch"
    estimates: NestedKey = "estimates"
    lagrange_multiplier: NestedKey = "lagrange_multiplier"
    dead: NestedKey = "dead"


def sampled_step_inputs(step: Keyed | KeyedModule, tensordict: TensorDictBase) -> tuple[TensorDictBase, ...]:
    """``(batch, estimates, λ, dead)`` from a sampled primal step's input, under the step's key names."""
    keys = step.tensor_keys
    return tuple(tensordict.get(k) for k in (keys.batch, keys.estimates, keys.lagrange_multiplier, keys.dead))


class PrimalStep(Protocol):
    """The one primal-step interface of both trainers (docs/algorithms.md §protocol): a loss and its optimiser,
    with the epochs or inner steps as the loop around them, called on one TensorDict whose keys the step declares in
    ``_AcceptedKeys`` (renamed by ``set_keys``); it updates its policy in place and returns its diagnostics
    (``[*P]`` each; may be empty). The tabular trainer passes ``probs``, ``q_value``, ``advantage`` and
    ``state_weight`` (:class:`PolicyUpdate`), the on-policy one the :class:`SampledStepKeys`."""

    def __call__(self, tensordict: TensorDictBase) -> Mapping[str, torch.Tensor]: ...
