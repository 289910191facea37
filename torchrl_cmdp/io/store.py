"""Results store: one directory per run, owned by one configuration and one process at a time, written so that an
interrupted run never looks complete (docs/conventions.md §run directories, §fingerprint).

A run directory holds ``config.json`` (the configuration that owns it and its fingerprint, written when the run
starts), ``metrics.csv`` and, written last and atomically, ``complete.json`` with the fingerprint, the run's
configuration, its row count and the SHA-256 of ``metrics.csv``. A run counts as complete only when the marker
exists, its fingerprint equals the requested one and ``metrics.csv`` still has the recorded hash, so a re-run sweep
skips finished runs and redoes missing, interrupted or damaged ones. A directory owned by a different configuration
is never written to, and while a process holds a run directory (an ``flock`` on ``.lock``, released by the kernel
when the process ends, however it ends) a second one is refused.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import subprocess
import weakref
from collections.abc import Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any

from torchrl_cmdp.io.files import atomic_write, sha256_of
from torchrl_cmdp.io.tables import Table

#: Configuration entries that cannot change a run's results: progress bars, threads, the figure, the logger beside
#: ``metrics.csv``, resuming and the checkpoint cadence (Hydra's own paths are not in a job's configuration).
VOLATILE_KEYS = ("progress", "threads", "workers", "figure", "logger", "resume", "checkpoint_every")


class RunDirectoryConflict(ValueError):
    """The run directory belongs to a run of another configuration."""


class IncompleteRunError(RuntimeError):
    """The run directory holds no complete, undamaged run of the requested configuration."""


class RunDirectoryBusy(RunDirectoryConflict):
    """Another process holds the run directory."""


def comparable_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """``config`` (a dict or an OmegaConf ``DictConfig``) without :data:`VOLATILE_KEYS`, as JSON values."""
    return json.loads(json.dumps(_plain({k: v for k, v in config.items() if k not in VOLATILE_KEYS}), default=str))


def _plain(value: Any) -> Any:
    """Mappings and sequences (OmegaConf's containers among them) as dicts and lists."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, Sequence) and not isinstance(value, (str, bytes)):
        return [_plain(v) for v in value]
    return value


@cache
def code_version() -> dict[str, str | None]:
    """The package's version (``torchrl_cmdp.__version__``, the imported code's) and, where the code is a git
    checkout, its commit (``None`` elsewhere)."""
    import torchrl_cmdp

    version = torchrl_cmdp.__version__
    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "HEAD"],
                cwd=Path(__file__).resolve().parent,
                capture_output=True,
                text=True,
                timeout=10,
                check=True,
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"version": version, "commit": commit}


def fingerprint(config: Mapping[str, Any]) -> str:
    """A run's identity: 16 hex digits of SHA-256 over its :func:`comparable_config` (keys sorted) and the package
    version. The git commit is recorded beside it (:func:`identity`) but not hashed: a commit that changes no
    numbers must not make a day of finished benchmark cells look foreign (docs/conventions.md §fingerprint)."""
    text = json.dumps({"config": comparable_config(config), "version": code_version()["version"]}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def identity(config: Mapping[str, Any]) -> dict[str, Any]:
    """What ``config.json``, ``complete.json`` and every checkpoint record of a run's identity."""
    return {"fingerprint": fingerprint(config), **code_version()}


def differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    """``key: old → new`` for every leaf where two configurations differ (dotted keys, sorted)."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new), key=str):
            out += differences(old.get(key, "<absent>"), new.get(key, "<absent>"), f"{prefix}{key}.")
        return out
    return [] if old == new else [f"{prefix.rstrip('.')}: {json.dumps(old)} → {json.dumps(new)}"]


class RunStore:
    """The files of one run directory."""

    CONFIG = "config.json"
    MARKER = "complete.json"
    METRICS = "metrics.csv"
    LOCK = ".lock"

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

    def lock(self) -> None:
        """Hold the run directory for this process (an exclusive ``flock`` on ``.lock``, kept until the process
        ends: the kernel releases it when the process dies, so a killed run leaves nothing stuck); another process
        holding it is :class:`RunDirectoryBusy`. Nothing else is written."""
        if getattr(self, "_lock", None) is not None:
            return
        self.directory.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.directory / self.LOCK, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            error = self._busy(fd)
            os.close(fd)
            raise error from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._lock = weakref.finalize(self, os.close, fd)  # released when this store goes, at the latest

    def check_free(self) -> None:
        """Raise :class:`RunDirectoryBusy` if another process holds the directory; writes nothing (a run that has
        not started yet asks this before it touches the directory)."""
        path = self.directory / self.LOCK
        if not path.is_file():
            return
        fd = os.open(path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise self._busy(fd) from None
        finally:
            os.close(fd)

    def _busy(self, fd: int) -> RunDirectoryBusy:
        """The error for a directory another process holds, naming it by the pid its lock file records."""
        holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
        return RunDirectoryBusy(
            f"the run directory {self.directory} is in use by another process (pid {holder}); wait for it to end or "
            "choose another hydra.run.dir."
        )

    def unlock(self) -> None:
        """Release the run directory (closing the descriptor releases the ``flock``)."""
        if getattr(self, "_lock", None) is not None:
            self._lock()
            self._lock = None

    def owner(self) -> dict[str, Any] | None:
        """The owner record of ``config.json`` (``fingerprint``, ``version``, ``commit``, ``config``); a file of the
        layout before fingerprints (the bare configuration) reads as ``{"config": …}``."""
        record = self._read_json(self.CONFIG)
        if record is None:
            return None
        return record if "fingerprint" in record and "config" in record else {"config": record}

    def check(self, config: Mapping[str, Any]) -> None:
        """Raise :class:`RunDirectoryConflict` if the directory belongs to a run of another fingerprint, naming
        every differing key with its old and new value; nothing is written."""
        wanted, mine = comparable_config(config), fingerprint(config)
        marker = self._read_json(self.MARKER)
        for existing in (self.owner(), marker):
            if existing is None or existing.get("config") is None:
                continue
            if existing.get("fingerprint", mine) != mine or existing["config"] != wanted:
                changed = differences(existing["config"], wanted)
                if existing.get("version") != code_version()["version"] and "version" in existing:
                    changed.append(f"torchrl_cmdp version: {existing['version']} → {code_version()['version']}")
                raise RunDirectoryConflict(
                    f"the run directory {self.directory} holds a run of another configuration (fingerprint "
                    f"{existing.get('fingerprint', 'none')} → {mine}; {'; '.join(changed) or 'the code version'}); "
                    "choose another hydra.run.dir, or delete it to start afresh."
                )

    def claim(self, config: Mapping[str, Any]) -> None:
        """Make the directory this process's and this configuration's: :meth:`lock`, :meth:`check`, then record the
        owner in ``config.json`` (created exclusively), so of two runs started at once the second stops before it
        writes anything."""
        self.lock()
        self.check(config)
        path = self.directory / self.CONFIG
        record = {**identity(config), "config": comparable_config(config)}
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            if self.owner().get("fingerprint") is None:  # the layout before fingerprints, same configuration
                atomic_write(path, lambda f: json.dump(record, f, indent=1))
            return
        with os.fdopen(fd, "w") as f:
            json.dump(record, f, indent=1)

    def is_complete(self, config: Mapping[str, Any]) -> bool:
        """The run with ``config`` finished here (marker, same configuration, ``metrics.csv`` unchanged)."""
        record = self._read_json(self.MARKER)
        if record is None or not self.metrics_path.is_file():
            return False
        return (
            record.get("config") == comparable_config(config)
            and record.get("fingerprint", fingerprint(config)) == fingerprint(config)
            and record.get("sha256") == sha256_of(self.metrics_path)
        )

    def read(self, config: Mapping[str, Any]) -> Table:
        """The metrics of the complete run of ``config`` (checked against the marker's hash)."""
        if not self.is_complete(config):
            raise IncompleteRunError(
                f"{self.directory} holds no complete run of this configuration (missing, unfinished, or "
                f"{self.METRICS} changed since it was written)."
            )
        return Table.read_csv(self.metrics_path)

    def marker(self) -> dict[str, Any] | None:
        """The completion marker's record (``None``: no readable one)."""
        return self._read_json(self.MARKER)

    def write(self, table: Table, config: Mapping[str, Any], **extra: Any) -> Path:
        """Write ``metrics.csv`` and then the completion marker (with the metrics' hash), each atomically."""
        (self.directory / self.MARKER).unlink(missing_ok=True)
        table.write_csv(self.metrics_path)
        return self.complete(config, **extra)

    def complete(self, config: Mapping[str, Any], **extra: Any) -> Path:
        """Write the completion marker of the ``metrics.csv`` on disk (its hash, row count and the fingerprint)."""
        with open(self.metrics_path) as f:
            rows = max(sum(1 for _ in f) - 1, 0)
        record = {
            "rows": rows,
            "sha256": sha256_of(self.metrics_path),
            **identity(config),
            "config": comparable_config(config),
            **extra,
        }
        atomic_write(self.directory / self.MARKER, lambda f: json.dump(record, f, indent=1))
        return self.metrics_path
