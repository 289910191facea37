"""The dual player's loss: the multiplier as a parameter of a loss and an optimiser (docs/algorithms.md §dual)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule


class LagrangeDualLoss(LossModule):
    """``loss_multiplier = Σ_problems Σ_k λ_k · slack_k`` — for a cost ``−Σ_k λ_k (Ĉ_k − d_k)``, OmniSafe's
    ``compute_lambda_loss`` — whose gradient in ``λ`` is the slack: any optimiser on it is a dual rule
    (:class:`~torchrl_cmdp.modules.OptimizerRule`; projected gradient descent is SGD on it, CBP's dual is
    :class:`~torchrl_cmdp.optim.COCOB` on it), followed by the multiplier's projection onto ``[0, λ_max]``.

    Reads ``lagrange_multiplier`` ``[*P, K]`` (a leaf with ``requires_grad``) and ``slack`` ``[*P, K]``
    (``ConstraintSet.slack`` of the estimated constraint values; ``d − Ĉ`` for a cost).
    """

    @dataclass
    class _AcceptedKeys:
        lagrange_multiplier: NestedKey = "lagrange_multiplier"
        slack: NestedKey = "slack"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    @property
    def in_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.lagrange_multiplier, self.tensor_keys.slack]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_multiplier"]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        multiplier = tensordict.get(self.tensor_keys.lagrange_multiplier)
        slack = tensordict.get(self.tensor_keys.slack).detach().to(multiplier)
        if slack.shape != multiplier.shape:
            raise ValueError(f"slack {tuple(slack.shape)} must have the multiplier's shape {tuple(multiplier.shape)}.")
        return TensorDict(loss_multiplier=(multiplier * slack).sum(), batch_size=[])


def dual_loss_gradient_step(
    loss: LagrangeDualLoss, optimizer: torch.optim.Optimizer, parameter: torch.Tensor, slack: torch.Tensor
) -> None:
    """One optimiser step of ``parameter`` (``λ``) on ``loss`` at ``slack``."""
    optimizer.zero_grad(set_to_none=True)
    with torch.enable_grad():
        out = loss(
            TensorDict({loss.tensor_keys.lagrange_multiplier: parameter, loss.tensor_keys.slack: slack}, batch_size=[])
        )
        out["loss_multiplier"].backward()
    optimizer.step()
    parameter.grad = None
