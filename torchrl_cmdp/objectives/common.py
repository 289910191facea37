"""Helpers shared by the losses."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase


def total_loss(losses: TensorDictBase) -> torch.Tensor:
    """The sum of a loss TensorDict's ``loss_*`` entries (TorchRL's convention for what to back-propagate)."""
    return sum(value for key, value in losses.items() if isinstance(key, str) and key.startswith("loss_"))
