"""Results on disk: tidy tables, the run store, metrics rows and checkpoints, atomic writes."""

from torchrl_cmdp.io.tables import Table

__all__ = ["Table"]
