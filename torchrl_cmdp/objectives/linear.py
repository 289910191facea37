"""The linear surrogate GDA's NPG step and CBP's KT step differentiate (docs/algorithms.md §GDA, §CBP)."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule


class LinearSurrogateLoss(LossModule):
    """``loss_objective = −Σ_i s_i θ_i``: a parameter ``θ`` against a slope ``s`` fixed during the step (read from
    the input's ``slope`` entry, detached), so ``∂ℓ/∂θ = −s``.

    * GDA's tabular NPG step: ``θ`` the softmax logits, ``s = α_π Q_L``; one SGD step of size 1 gives
      ``θ ← θ + α_π Q_L``, i.e. ``π' ∝ π exp(α_π Q_L)`` (docs/algorithms.md §GDA);
    * CBP's KT step: ``θ`` the bets ``w``, ``s = g̃`` the centred coin outcomes; the
      :class:`~torchrl_cmdp.optim.KT` optimiser's outcome is ``−∂ℓ/∂w = g̃`` (docs/algorithms.md §CBP).

    Args:
        parameter: ``θ`` (any shape; the slope has the same).
    """

    @dataclass
    class _AcceptedKeys:
        slope: NestedKey = "slope"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, parameter: nn.Parameter) -> None:
        super().__init__()
        self.parameter = parameter

    @property
    def in_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.slope]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_objective"]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        slope, shape = tensordict.get(self.tensor_keys.slope).detach(), tuple(self.parameter.shape)
        if slope.shape != shape:
            raise ValueError(f"slope {tuple(slope.shape)} must have the parameter's shape {shape}.")
        return TensorDict(loss_objective=-(slope * self.parameter).sum(), batch_size=[])
