"""Optimisers for the primal and dual steps (docs/algorithms.md): coin betting with no learning rate (``KT``,
``COCOB``) and the KL-trust-region natural-gradient step (``NaturalGradient``)."""

from torchrl_cmdp.optim.coin_betting import COCOB, KT
from torchrl_cmdp.optim.natural_gradient import NaturalGradient, mean_kl

__all__ = ["COCOB", "KT", "NaturalGradient", "mean_kl"]
