"""Results store: one directory per run, written so that an interrupted run never looks complete.

A run directory holds ``config.json`` (the configuration that owns it, written when the run starts),
``metrics.csv`` (written atomically) and, written last and also atomically, ``complete.json`` with the run's
configuration, its row count and the SHA-256 of ``metrics.csv``. A run counts as complete only when the marker
exists, its configuration equals the requested one and ``metrics.csv`` still has the recorded hash, so a
re-run sweep skips finished runs and redoes missing, interrupted or damaged ones. A directory owned by a
different configuration is never written to (docs/conventions.md §run directories).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from torchrl_cmdp.io.files import atomic_write, sha256_of
from torchrl_cmdp.io.tables import Table

#: Configuration entries that do not change a run's results.
VOLATILE_KEYS = ("progress", "threads", "workers", "figure", "resume", "checkpoint_every")


class RunDirectoryConflict(ValueError):
    """The run directory belongs to a run of another configuration."""


class IncompleteRunError(RuntimeError):
    """The run directory holds no complete, undamaged run of the requested configuration."""


def comparable_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """``config`` without :data:`VOLATILE_KEYS`, as JSON values."""
    return json.loads(json.dumps({k: v for k, v in config.items() if k not in VOLATILE_KEYS}, default=str))


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b), key=str):
            out += _differences(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if a == b else [prefix.rstrip(".")]


class RunStore:
    """The files of one run directory."""

    CONFIG = "config.json"
    MARKER = "complete.json"
    METRICS = "metrics.csv"

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)

    @property
    def metrics_path(self) -> Path:
        return self.directory / self.METRICS

    def _read_json(self, name: str) -> dict[str, Any] | None:
        try:
            return json.loads((self.directory / name).read_text())
        except (OSError, ValueError):
            return None

    def claim(self, config: Mapping[str, Any]) -> None:
        """Make the directory this configuration's, or raise :class:`RunDirectoryConflict` if another owns it.

        The owner is recorded in ``config.json``, created exclusively, so of two runs started at once in one
        directory with different configurations the second one stops before it writes anything.
        """
        wanted = comparable_config(config)
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.directory / self.CONFIG
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            owner = self._read_json(self.CONFIG)
        else:
            with os.fdopen(fd, "w") as f:
                json.dump(wanted, f, indent=1)
            owner = None
        marker = self._read_json(self.MARKER)
        for existing in (owner, marker and marker.get("config")):
            if existing is not None and existing != wanted:
                differ = ", ".join(_differences(existing, wanted)[:5])
                raise RunDirectoryConflict(
                    f"the run directory {self.directory} holds a run of another configuration (differing in: "
                    f"{differ}); choose another hydra.run.dir or delete it."
                )

    def is_complete(self, config: Mapping[str, Any]) -> bool:
        """The run with ``config`` finished here (marker, same configuration, ``metrics.csv`` unchanged)."""
        record = self._read_json(self.MARKER)
        if record is None or not self.metrics_path.is_file():
            return False
        return record.get("config") == comparable_config(config) and record.get("sha256") == sha256_of(
            self.metrics_path
        )

    def read(self, config: Mapping[str, Any]) -> Table:
        """The metrics of the complete run of ``config`` (checked against the marker's hash)."""
        if not self.is_complete(config):
            raise IncompleteRunError(
                f"{self.directory} holds no complete run of this configuration (missing, unfinished, or "
                f"{self.METRICS} changed since it was written)."
            )
        return Table.read_csv(self.metrics_path)

    def write(self, table: Table, config: Mapping[str, Any], **extra: Any) -> Path:
        """Write ``metrics.csv`` and then the completion marker (with the metrics' hash), each atomically."""
        (self.directory / self.MARKER).unlink(missing_ok=True)
        table.write_csv(self.metrics_path)
        record = {
            "rows": len(table),
            "sha256": sha256_of(self.metrics_path),
            "config": comparable_config(config),
            **extra,
        }
        atomic_write(self.directory / self.MARKER, lambda f: json.dump(record, f, indent=1))
        return self.metrics_path
