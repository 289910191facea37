"""A run's metrics through TorchRL's loggers (``torchrl.record.loggers``) beside the tidy ``metrics.csv``
(docs/conventions.md §logging)."""

from __future__ import annotations

import importlib.util
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

#: ``logger=`` → the package it needs (the CSV is the run's own ``metrics.csv``, written whatever the logger)
LOGGERS: dict[str, str | None] = {"csv": None, "tensorboard": "tensorboard", "wandb": "wandb", "mlflow": "mlflow"}


class MetricsLogger:
    """Sends each new ``metrics.csv`` row to a TorchRL logger: every numeric column of a row as the scalar
    ``<id>/<column>`` (``id`` the row's identifying columns, e.g. ``seed1``) at step ``iteration``.

    Args:
        kind: ``"csv"`` (nothing beside ``metrics.csv``), ``"tensorboard"``, ``"wandb"`` or ``"mlflow"``.
        log_dir: where the logger writes (the run directory).
        experiment_name: the run's name for the logger.
        id_columns: the columns that identify a row's problem (their values name its scalars).
    """

    def __init__(self, kind: str, log_dir: str | os.PathLike, experiment_name: str, id_columns: Sequence[str]) -> None:
        if kind not in LOGGERS:
            raise ValueError(f"logger must be one of {sorted(LOGGERS)}, got {kind!r}.")
        package = LOGGERS[kind]
        if package is not None and importlib.util.find_spec(package) is None:
            raise ValueError(f"logger={kind} needs {package}: pip install -e '.[{package}]'.")
        self.kind, self.id_columns = kind, tuple(id_columns)
        self.logger = None
        if kind != "csv":
            from torchrl.record.loggers import get_logger

            self.logger = get_logger(kind, logger_name=str(log_dir), experiment_name=experiment_name)

    def log(self, rows: Iterable[Mapping[str, Any]]) -> None:
        if self.logger is None:
            return
        for row in rows:
            prefix = "_".join(f"{c}{row[c]}" if c == "seed" else str(row[c]) for c in self.id_columns if c in row)
            step = int(row["iteration"])
            for column, value in row.items():
                if column in self.id_columns or column == "iteration" or not isinstance(value, (int, float)):
                    continue
                if isinstance(value, float) and not math.isfinite(value):
                    continue
                self.logger.log_scalar(f"{prefix}/{column}", float(value), step=step)

    def flush(self) -> None:
        """Write what the logger buffers (TensorBoard's writer keeps events in memory until flushed)."""
        experiment = getattr(self.logger, "experiment", None)
        if experiment is not None and hasattr(experiment, "flush"):
            experiment.flush()
