"""TorchRL's clipped PPO loss, its diagnostics per sample under ``reduction="none"`` (docs/neural.md §trainer)."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.objectives import ClipPPOLoss

from torchrl_cmdp.objectives.common import KLEstimator, approximate_kl, check_kl_estimator


class PerSampleClipPPOLoss(ClipPPOLoss):
    """``ClipPPOLoss`` whose ``kl_approx`` stays per sample when ``reduction="none"``, as its ``loss_objective``
    does: TorchRL averages ``kl_approx`` over the whole batch, which would mix the independent problems (seeds) of a
    stacked batch, whose actors stop on their own KL (:class:`~torchrl_cmdp.updates.LossEpochs`). With any other
    reduction it is ``ClipPPOLoss``.

    ``kl_approx``: the estimator (:func:`~torchrl_cmdp.objectives.common.approximate_kl`, docs/neural.md §KL) —
    ``"log_ratio"`` (default) ``log π_t(a|s) − log π_θ(a|s)``, TorchRL's own, or ``"ratio"`` ``(r − 1) − log r``,
    the other losses' (``SMDPOLoss``, ``LagrangianPGLoss``), so a target KL means the same for every preset. The
    log-ratio is taken from ``_log_weight``, the method TorchRL's own ``ClipPPOLoss`` subclasses override (its
    ``GRPOLoss``); reading it otherwise costs another pass of the actor per minibatch."""

    def __init__(self, *args: Any, kl_approx: KLEstimator = "log_ratio", **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.kl_approx = check_kl_estimator(kl_approx, "kl_approx")

    def _log_weight(self, *args: Any, **kwargs: Any):
        out = super()._log_weight(*args, **kwargs)
        self._sample_kl = approximate_kl(out[0].detach(), self.kl_approx)  # out[0]: log π_θ − log π_t, [..., 1]
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super().forward(tensordict)
        if self.reduction == "none":
            kl = self._sample_kl
            out.set("kl_approx", kl.reshape(out.get("loss_objective").shape) if kl.numel() > 1 else kl)
        elif self.kl_approx != "log_ratio":
            out.set("kl_approx", self._sample_kl.mean())
        self._sample_kl = None
        return out

    _sample_kl: torch.Tensor | None = None
