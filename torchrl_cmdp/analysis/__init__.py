"""Tidy metric tables, confidence intervals and the seed's figures."""

from torchrl_cmdp.analysis.tables import Table

__all__ = ["Table"]
