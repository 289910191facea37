"""Results store: one directory per run, written so that an interrupted run never looks complete.

A run directory holds ``metrics.csv`` (written atomically, :meth:`Table.write_csv`) and, written last and also
atomically, ``complete.json`` with the run's configuration and row count. A run counts as complete only when
the marker exists, its configuration equals the requested one and ``metrics.csv`` has the recorded number of
rows, so a re-run sweep skips finished runs and redoes missing, interrupted or truncated ones.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from torchrl_cmdp.analysis.tables import Table

#: Configuration entries that do not change a run's results.
VOLATILE_KEYS = ("progress", "threads", "figure", "resume")


def _comparable(config: Mapping[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps({k: v for k, v in config.items() if k not in VOLATILE_KEYS}, default=str))


class RunStore:
    """The files of one run directory."""

    MARKER = "complete.json"
    METRICS = "metrics.csv"

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)

    @property
    def metrics_path(self) -> Path:
        return self.directory / self.METRICS

    def is_complete(self, config: Mapping[str, Any]) -> bool:
        """The run with ``config`` finished here (marker, same configuration, untruncated metrics)."""
        marker = self.directory / self.MARKER
        if not marker.is_file() or not self.metrics_path.is_file():
            return False
        try:
            record = json.loads(marker.read_text())
            with open(self.metrics_path) as f:
                rows = sum(1 for _ in f) - 1
        except (OSError, ValueError):
            return False
        return record.get("rows") == rows and record.get("config") == _comparable(config)

    def write(self, table: Table, config: Mapping[str, Any]) -> Path:
        """Write ``metrics.csv`` and then the completion marker, each atomically."""
        (self.directory / self.MARKER).unlink(missing_ok=True)
        table.write_csv(self.metrics_path)
        payload = json.dumps({"rows": len(table), "config": _comparable(config)}, indent=1)
        fd, tmp = tempfile.mkstemp(prefix=".complete.", suffix=".tmp", dir=self.directory)
        with os.fdopen(fd, "w") as f:
            f.write(payload)
        os.replace(tmp, self.directory / self.MARKER)
        return self.metrics_path
