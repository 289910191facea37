"""Estimators of the current policies' Q, V and J: exact (model-based) and TD from samples (model-free)."""

from torchrl_cmdp.estimators.advantages import ConstrainedGAE
from torchrl_cmdp.estimators.config import ESTIMATORS, EstimatorConfig
from torchrl_cmdp.estimators.episodes import EpisodeCostWindow, FirstEpisodeReturns, MonteCarloReturns
from torchrl_cmdp.estimators.exact import ExactEstimator, TabularEstimator
from torchrl_cmdp.estimators.samplers import CollectorSampler, GenerativeSampler, InverseCDFTable
from torchrl_cmdp.estimators.td import TDEstimator, TransitionSampler

__all__ = [
    "CollectorSampler",
    "ConstrainedGAE",
    "ESTIMATORS",
    "EpisodeCostWindow",
    "EstimatorConfig",
    "ExactEstimator",
    "FirstEpisodeReturns",
    "GenerativeSampler",
    "InverseCDFTable",
    "MonteCarloReturns",
    "TDEstimator",
    "TabularEstimator",
    "TransitionSampler",
]
