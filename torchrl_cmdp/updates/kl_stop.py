"""The per-seed KL early stop of the epochs (docs/neural.md §trainer)."""

from __future__ import annotations

import torch

from torchrl_cmdp.updates.seeds import SeedMasks
from torchrl_cmdp.utils import as_hyperparameter

#: when the KL is checked
KL_CHECKS = ("epoch", "minibatch")


class KLStop:
    """A seed stops once its KL from ``π_t`` exceeds ``target_kl``.

    Args:
        target_kl: the bound (``None``: never stop).
        check: ``"epoch"`` — after each epoch, on the mean ``kl_approx`` of its minibatches: the seed's actor and
            critics stop (OmniSafe's loop breaks); ``"minibatch"`` — before each actor step, on the minibatch's
            ``kl_approx``: the actor stops as soon as it has left the region, the critics finish their epochs (for
            steps with no learning rate to bound them, e.g. coin betting).
    """

    def __init__(self, target_kl: float | None = None, check: str = "epoch") -> None:
        self.target_kl = None if target_kl is None else float(as_hyperparameter(target_kl, "target_kl"))
        if check not in KL_CHECKS:
            raise ValueError(f"kl_check must be 'epoch' or 'minibatch', got {check!r}.")
        self.check = check

    def minibatch(self, kl: torch.Tensor, masks: SeedMasks) -> None:
        """Before the actor steps on a minibatch whose per-seed KL is ``kl``."""
        if self.check == "minibatch" and self.target_kl is not None:
            masks.actor = masks.actor & ~(kl > self.target_kl)

    def epoch(self, mean_kl: torch.Tensor, in_epoch: torch.Tensor, masks: SeedMasks) -> None:
        """After an epoch the seeds ``in_epoch`` ran, with the per-seed mean KL of its minibatches."""
        if self.check == "epoch" and self.target_kl is not None:
            stop = in_epoch & (mean_kl > self.target_kl)
            masks.actor, masks.critic = masks.actor & ~stop, masks.critic & ~stop
