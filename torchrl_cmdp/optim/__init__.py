"""Optimisers for the primal and dual steps (docs/algorithms.md): coin betting with no learning rate (``KT``,
``COCOB``), Adam with one step count per seed (``ProblemAdam``), the KL-trust-region natural-gradient step
(``NaturalGradient``) and CPO's constrained one (``CPOStep``) with their contract (``TrustRegionProblem``), and the
per-seed step of any optimiser over stacked seeds (``PerSeedStep``)."""

from torchrl_cmdp.optim.adam import ProblemAdam
from torchrl_cmdp.optim.coin_betting import COCOB, KT
from torchrl_cmdp.optim.cpo import CPOStep, cpo_dual
from torchrl_cmdp.optim.natural_gradient import NaturalGradient, mean_kl
from torchrl_cmdp.optim.per_seed import PerSeedStep, clip_grad_norm_per_problem, frozen, masked_step
from torchrl_cmdp.optim.trust_region import TrustRegionLoss, TrustRegionProblem

__all__ = [
    "COCOB",
    "CPOStep",
    "KT",
    "NaturalGradient",
    "PerSeedStep",
    "ProblemAdam",
    "TrustRegionLoss",
    "TrustRegionProblem",
    "clip_grad_norm_per_problem",
    "cpo_dual",
    "frozen",
    "masked_step",
    "mean_kl",
]
