"""Estimators of the current policies' Q, V and J (exact model-based; sampled estimators build on the same base)."""

from torchrl_cmdp.estimators.exact import ExactEstimator, TabularEstimator

__all__ = ["ExactEstimator", "TabularEstimator"]
