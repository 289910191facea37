"""Estimators of the current policies' Q, V and J: exact (model-based), TD from samples (model-free), and the
on-policy trainer's estimators of a collected batch (LSTDQ on CartPole's trajectories, GAE and episode costs)."""

from torchrl_cmdp.estimators.advantages import ConstrainedGAE
from torchrl_cmdp.estimators.config import ESTIMATORS, EstimatorConfig
from torchrl_cmdp.estimators.episodes import EpisodeCostWindow, FirstEpisodeReturns, MonteCarloReturns
from torchrl_cmdp.estimators.exact import ExactEstimator, TabularEstimator
from torchrl_cmdp.estimators.lstdq import LSTDQEstimator
from torchrl_cmdp.estimators.on_policy import EpisodeEstimator, GAEEpisodeEstimator, LSTDQTrajectoryEstimator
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
    "EpisodeEstimator",
    "GAEEpisodeEstimator",
    "GenerativeSampler",
    "InverseCDFTable",
    "LSTDQEstimator",
    "LSTDQTrajectoryEstimator",
    "MonteCarloReturns",
    "TDEstimator",
    "TabularEstimator",
    "TransitionSampler",
]
