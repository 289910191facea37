"""Optimisers for the primal and dual steps (docs/algorithms.md): coin betting with no learning rate (``KT``,
``COCOB``), Adam with one step count per seed (``ProblemAdam``), the KL-trust-region natural-gradient step
(``NaturalGradient``) and CPO's constrained one (``CPOStep``)."""

from torchrl_cmdp.optim.adam import ProblemAdam
from torchrl_cmdp.optim.coin_betting import COCOB, KT
from torchrl_cmdp.optim.cpo import CPOStep, cpo_dual
from torchrl_cmdp.optim.natural_gradient import NaturalGradient, mean_kl

__all__ = ["COCOB", "CPOStep", "KT", "NaturalGradient", "ProblemAdam", "cpo_dual", "mean_kl"]
