"""TorchRL's clipped PPO loss, its diagnostics per sample under ``reduction="none"`` (docs/neural.md §trainer)."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.objectives import ClipPPOLoss


class PerSampleClipPPOLoss(ClipPPOLoss):
    """``ClipPPOLoss`` whose ``kl_approx`` (``log π_t(a|s) − log π_θ(a|s)``) stays per sample when
    ``reduction="none"``, as its ``loss_objective`` does: TorchRL averages ``kl_approx`` over the whole batch,
    which would mix the independent problems (seeds) of a stacked batch, whose actors stop on their own KL
    (:class:`~torchrl_cmdp.updates.LossEpochs`). With any other reduction it is ``ClipPPOLoss``."""

    def _log_weight(self, *args: Any, **kwargs: Any):
        out = super()._log_weight(*args, **kwargs)
        self._sample_kl = out[2]
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super().forward(tensordict)
        if self.reduction == "none":
            kl = self._sample_kl.detach()
            out.set("kl_approx", kl.reshape(out.get("loss_objective").shape) if kl.numel() > 1 else kl)
        self._sample_kl = None
        return out

    _sample_kl: torch.Tensor | None = None
