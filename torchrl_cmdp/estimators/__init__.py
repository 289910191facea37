"""Estimators of the current policies' Q, V and J: exact (model-based) and TD from samples (model-free)."""

from torchrl_cmdp.estimators.config import ESTIMATORS, EstimatorConfig
from torchrl_cmdp.estimators.exact import ExactEstimator, TabularEstimator
from torchrl_cmdp.estimators.samplers import CollectorSampler, GenerativeSampler, InverseCDFTable
from torchrl_cmdp.estimators.td import TDEstimator, TransitionSampler

__all__ = [
    "ESTIMATORS",
    "CollectorSampler",
    "EstimatorConfig",
    "ExactEstimator",
    "GenerativeSampler",
    "InverseCDFTable",
    "TDEstimator",
    "TabularEstimator",
    "TransitionSampler",
]
