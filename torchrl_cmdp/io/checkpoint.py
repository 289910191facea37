"""Per-iteration metrics rows, and the checkpoints of every trainer (docs/conventions.md §resume).

``metrics.csv`` gets one row per (problem, iteration), appended and flushed as each iteration ends, so a run
that fails keeps every finished iteration. A checkpoint (``checkpoint.pt``, written atomically) holds the
trainer's state, the next iteration and the rows so far; resuming rewrites ``metrics.csv`` from those rows, so
rows written after the checkpoint by a killed process are dropped and recomputed identically.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import os
import pickle
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from torchrl_cmdp.io.files import atomic_write, default_file_mode, first_line
from torchrl_cmdp.io.tables import Table

#: the columns that measure time, not results: a resumed or re-run run equals another in every other column
TIMING_COLUMNS = ("seconds", "cpu_seconds", "eval_seconds", "raw_seconds_per_1e6")


class MetricsCSV:
    """A tidy CSV of per-(problem, iteration) rows.

    Args:
        path: the file (``None``: rows kept in memory only).
        static: columns with one value for the whole run (e.g. hyperparameters), after ``iteration``.
        problem_columns: per problem, its identifying columns, first (e.g. ``[{"algorithm": "smdpo", "seed": 1},
            …]``).
    """

    def __init__(
        self, path: str | os.PathLike | None, static: Mapping[str, Any], problem_columns: Sequence[Mapping]
    ) -> None:
        self.path = None if path is None else Path(path)
        self.static = dict(static)
        self.problem_columns = [dict(c) for c in problem_columns]
        self.rows: list[dict[str, Any]] = []
        self._fields: list[str] | None = None

    def append(self, iteration: int, metrics: TensorDictBase, keep: torch.Tensor | None = None) -> list[dict[str, Any]]:
        """Add one iteration's metrics (a TensorDict of batch ``[P]`` or ``[]``) and flush them to the file;
        ``keep [P]`` (optional): the problems that get a row (a diverged problem's rows end before it diverged)."""
        flat = metrics.reshape(-1) if metrics.batch_dims else metrics.unsqueeze(0)
        kept = [True] * len(self.problem_columns) if keep is None else keep.reshape(-1).tolist()
        new = []
        for p, columns in enumerate(self.problem_columns):
            if not kept[p]:
                continue
            row: dict[str, Any] = {**columns, "iteration": int(iteration), **self.static}
            for key, value in flat[p].items():
                _put(row, key, value)
            new.append(row)
        self.rows.extend(new)
        self._write(new, append=self._fields is not None)
        return new

    def restore(self, rows: list[dict[str, Any]]) -> None:
        """Rewrite the file with ``rows`` (from a checkpoint)."""
        self.rows = list(rows)
        self._fields = None
        self._write(self.rows, append=False)

    def table(self) -> Table:
        """The rows so far as a :class:`~torchrl_cmdp.io.tables.Table`."""
        columns = {name: [row[name] for row in self.rows] for name in self.rows[0]} if self.rows else {}
        return Table(
            {k: np.asarray(v, dtype=object if any(isinstance(x, str) for x in v) else None) for k, v in columns.items()}
        )

    def _write(self, rows: list[dict[str, Any]], append: bool) -> None:
        if self.path is None or (not rows and append):
            return
        if not rows:  # nothing yet: an empty file, the header comes with the first rows
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text("")
            return
        fields = self._fields or []
        new_fields = [k for row in rows for k in row if k not in fields]
        if new_fields:  # rows with columns the file has not (a later row's losses, an older checkpoint's rows)
            self._fields = list(dict.fromkeys([*fields, *new_fields]))
            if append:
                rows, append = self.rows, False  # the whole file again, the older rows' new cells empty
        self.path.parent.mkdir(parents=True, exist_ok=True)
        buffer = io.StringIO(newline="")
        writer = csv.DictWriter(buffer, fieldnames=self._fields, lineterminator="\r\n", restval="")
        if not append:
            writer.writeheader()
        writer.writerows(rows)
        write_rows(self.path, buffer.getvalue(), append)


class DiskFullError(OSError):
    """The disk filled while rows were written: the rows written before are on disk, whole."""


def write_rows(path: Path, text: str, append: bool) -> None:
    """Write (or append) ``text`` to ``path``; a failed write (a full disk) is undone to the file's size before it,
    so the rows already on disk stay whole and no half row is left, and raised as :class:`DiskFullError` naming the
    file (docs/conventions.md §faults)."""
    data = text.encode()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC), default_file_mode())
    try:
        start = os.lseek(fd, 0, os.SEEK_END)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
        except OSError as error:
            os.ftruncate(fd, start)
            raise DiskFullError(
                error.errno,
                f"writing {path} failed ({os.strerror(error.errno) if error.errno else error}); the rows before this "
                "iteration are on disk, whole: free space and re-run with resume=true to continue from the last "
                "checkpoint",
            ) from None
    finally:
        os.close(fd)


def _put(row: dict[str, Any], key: str, value: torch.Tensor) -> None:
    """One scalar column per entry; a ``[K]`` vector becomes ``key_0 … key_{K−1}``; metric names as logged."""
    name = _COLUMN_NAMES.get(key, key)
    value = value.detach().cpu()
    if value.ndim == 0:
        row[name] = _scalar(value)
    else:
        for k, v in enumerate(value.reshape(-1)):
            row[f"{name}_{k}"] = _scalar(v)


def _scalar(value: torch.Tensor) -> float | int:
    item = value.item()
    return item if isinstance(item, int) or not math.isfinite(item) else float(item)


#: trainer metric → CSV column (the other recipes' names: ``return``, ``cv_k``, ``lam_k``)
_COLUMN_NAMES = {"discounted_return": "return", "violation": "cv", "multiplier": "lam"}


def save_checkpoint(path: str | os.PathLike, state: Mapping[str, Any], blocks: BlockStore | None = None) -> None:
    """``torch.save`` to a temporary file beside ``path``, then an atomic rename. TensorDicts are stored as plain
    tagged dicts (:func:`_plain`), so the file loads with ``weights_only=True``. With ``blocks``, every tensor of at
    least :data:`LARGE_BYTES` is written to that :class:`BlockStore` and ``path`` holds its reference; the blocks no
    longer referenced are deleted once ``path`` is in place."""
    plain = _plain(dict(state))
    if blocks is not None:
        plain = blocks.put_all(plain)
    atomic_write(path, lambda f: torch.save(plain, f), binary=True)
    if blocks is not None:
        blocks.keep_only(plain)


_TENSORDICT = "__tensordict__"


def _plain(value: Any) -> Any:
    """``value`` with every TensorDict replaced by ``{"__tensordict__": its entries, "batch_size": [...]}``."""
    if isinstance(value, TensorDictBase):
        return {_TENSORDICT: _plain(value.to_dict()), "batch_size": list(value.batch_size)}
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    return value


def _restored(value: Any) -> Any:
    """The inverse of :func:`_plain`."""
    if isinstance(value, Mapping):
        if _TENSORDICT in value:
            return TensorDict(_restored(value[_TENSORDICT]), batch_size=value["batch_size"])
        return {k: _restored(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_restored(v) for v in value)
    return value


#: a checkpoint's tensor of at least this many bytes is kept in its :class:`BlockStore`, not in ``checkpoint.pt``
LARGE_BYTES = 2**20
#: the most bytes of one block (one row more where a row is larger)
BLOCK_BYTES = 4 * 2**20

_BLOCKS = "__blocks__"

#: what ``torch.load`` raises on a file that is truncated or damaged: its zip reader (``RuntimeError``, ``EOFError``,
#: ``OSError``) and, on bytes that are no zip at all, its legacy reader (``struct.error``, ``KeyError``, ``ValueError``)
_DAMAGED = (RuntimeError, EOFError, OSError, struct.error, KeyError, ValueError)


class BlockStore:
    """The large tensors of a checkpoint, as content-addressed blocks in a directory beside it (docs/conventions.md
    §resume). A tensor is cut along its first dim at fixed row boundaries (``BLOCK_BYTES // bytes per row`` rows a
    block); a block is the file ``<hash>.pt``, its hash that of its dtype, shape and bytes, and is written only if no
    file holds it yet. A tensor that grows by appended rows — a replay buffer between two checkpoints — therefore
    rewrites only its last block and the new ones, and no file is larger than ``BLOCK_BYTES`` (plus one row).

    A checkpoint names its blocks; :meth:`keep_only` deletes the others after the new checkpoint is in place, so a
    process killed while writing leaves the previous checkpoint whole.

    Args:
        directory: where the blocks are (created on the first write).
    """

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)

    def put_all(self, value: Any) -> Any:
        """``value`` (plain containers, from :func:`_plain`) with every tensor of at least :data:`LARGE_BYTES`
        replaced by the reference to its blocks."""
        if torch.is_tensor(value):
            large = value.dim() > 0 and value.numel() * value.element_size() >= LARGE_BYTES
            return self._put(value) if large else value
        if isinstance(value, Mapping):
            return {k: self.put_all(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return type(value)(self.put_all(v) for v in value)
        return value

    def get_all(self, value: Any, checkpoint: Path) -> Any:
        """The inverse of :meth:`put_all` (``checkpoint`` names the file in an error)."""
        if isinstance(value, Mapping):
            if _BLOCKS in value:
                return self._get(value, checkpoint)
            return {k: self.get_all(v, checkpoint) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return type(value)(self.get_all(v, checkpoint) for v in value)
        return value

    def keep_only(self, value: Any) -> None:
        """Delete every block that ``value``'s references do not name."""
        if not self.directory.is_dir():
            return
        named = {f"{h}.pt" for h in _block_names(value)}
        for file in self.directory.iterdir():
            if file.name not in named:
                file.unlink(missing_ok=True)

    def delete(self) -> None:
        """Every block and the directory."""
        self.keep_only(None)
        if self.directory.is_dir():
            self.directory.rmdir()

    def _put(self, tensor: torch.Tensor) -> dict[str, Any]:
        tensor = tensor.detach().cpu()
        row_bytes = max(1, tensor[0].numel() * tensor.element_size())
        rows = max(1, BLOCK_BYTES // row_bytes)
        names = []
        for start in range(0, tensor.shape[0], rows):
            block = tensor[start : start + rows].contiguous()
            digest = hashlib.blake2b(f"{block.dtype}{list(block.shape)}".encode(), digest_size=20)
            digest.update(block.reshape(-1).view(torch.uint8).numpy())
            name = digest.hexdigest()
            file = self.directory / f"{name}.pt"
            if not file.is_file():  # a block already stored keeps its file
                atomic_write(file, lambda f, b=block: torch.save(b.clone(), f), binary=True)
            names.append(name)
        return {_BLOCKS: names, "shape": list(tensor.shape), "dtype": str(tensor.dtype).removeprefix("torch.")}

    def _get(self, reference: Mapping[str, Any], checkpoint: Path) -> torch.Tensor:
        parts = []
        for name in reference[_BLOCKS]:
            file = self.directory / f"{name}.pt"
            try:
                part = torch.load(file, weights_only=True)
            except (*_DAMAGED, pickle.UnpicklingError) as error:
                part = error
            if not torch.is_tensor(part):
                reason = first_line(part, 80) if isinstance(part, BaseException) else "not a tensor"
                raise CorruptCheckpointError(
                    f"{checkpoint} names the block {file}, which is missing or damaged ({reason}); delete the "
                    "checkpoint and its blocks to start the run afresh."
                )
            parts.append(part)
        tensor = torch.cat(parts) if len(parts) > 1 else parts[0]
        shape, dtype = list(reference["shape"]), getattr(torch, str(reference["dtype"]), None)
        if list(tensor.shape) != shape or not isinstance(dtype, torch.dtype) or tensor.dtype != dtype:
            raise CorruptCheckpointError(f"{checkpoint}'s blocks in {self.directory} do not make its tensor {shape}.")
        return tensor


def _block_names(value: Any) -> list[str]:
    if isinstance(value, Mapping):
        if _BLOCKS in value:
            return list(value[_BLOCKS])
        return [n for v in value.values() for n in _block_names(v)]
    if isinstance(value, (list, tuple)):
        return [n for v in value for n in _block_names(v)]
    return []


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed from: the message names the file and what to do."""


class UntrustedCheckpointError(CheckpointError):
    """A file that is not one of our checkpoints (it needs code run to be unpickled): refused, nothing executed."""


class CorruptCheckpointError(CheckpointError):
    """A checkpoint that is truncated or damaged (not a readable torch file)."""


def load_checkpoint(path: str | os.PathLike, blocks: BlockStore | None = None) -> dict[str, Any]:
    """``torch.load(path, weights_only=True)``: our checkpoints hold tensors and plain containers only, so a file
    that needs anything else unpickled (a payload in a shared or downloaded run directory) is refused without
    executing it (docs/conventions.md §resume). ``blocks``: where its large tensors are (:class:`BlockStore`)."""
    try:
        plain = torch.load(path, weights_only=True)
    except _DAMAGED as error:
        raise CorruptCheckpointError(
            f"{path} is damaged ({first_line(error, 120)}); delete it to start the run afresh (or restore it from a "
            "copy)."
        ) from None
    except pickle.UnpicklingError as error:
        lines = [line.strip() for line in str(error).splitlines() if "GLOBAL" in line] or [type(error).__name__]
        reason = lines[0].split("error: ")[-1].split(" was not")[0]
        raise UntrustedCheckpointError(
            f"{path} is not a torchrl_cmdp checkpoint (it holds more than tensors and plain containers: {reason}); "
            "refused, nothing in it was executed."
        ) from None
    return _restored(plain if blocks is None else blocks.get_all(plain, Path(path)))


class Checkpoints:
    """A run's ``checkpoint.pt``, the one checkpoint mechanism of every trainer: when to save (every ``every``
    iterations), where, atomically, and whose it is (docs/conventions.md §resume).

    The on-policy trainers (CartPole, the neural recipe) save the trainer's ``state_dict``, the rows so far and the
    next iteration (:meth:`after`, :meth:`resume`); the batched tabular sweep saves its finished groups and the
    running group's snapshot (:meth:`save`, :meth:`load`) under an ``identity`` that a checkpoint of another sweep
    does not match.

    Its tensors of at least :data:`LARGE_BYTES` (a replay buffer) are blocks in ``checkpoint.blocks/`` beside it
    (:class:`BlockStore`): a checkpoint writes only the blocks that changed since the last.

    Every checkpoint records the run's ``fingerprint`` (docs/conventions.md §fingerprint): one saved under another
    fingerprint is refused, naming both.

    Args:
        path: the file (``None``: no checkpoints).
        every: the period in iterations (0: never).
        fingerprint: the run's fingerprint (``None``: not checked).
    """

    def __init__(self, path: str | os.PathLike | None, every: int, fingerprint: str | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.blocks = None if self.path is None else BlockStore(self.path.with_suffix(".blocks"))
        self.every = int(every)
        self.fingerprint = fingerprint

    @property
    def enabled(self) -> bool:
        return self.path is not None and self.every > 0

    def due(self, iterations_done: int) -> bool:
        """Whether a checkpoint is due after ``iterations_done`` iterations."""
        return self.enabled and iterations_done % self.every == 0

    def load(self, identity: str | None = None) -> dict[str, Any] | None:
        """The saved state (``None``: no file); one saved under another ``identity`` is an error."""
        if self.path is None or not self.path.is_file():
            return None
        state = load_checkpoint(self.path, self.blocks)
        saved = state.get("fingerprint")
        if state.get("identity") != identity or (saved and self.fingerprint and saved != self.fingerprint):
            detail = f" (fingerprint {saved} → {self.fingerprint})" if saved != self.fingerprint else ""
            raise CheckpointError(
                f"the checkpoint {self.path} belongs to another run{detail}; delete it or use another run directory."
            )
        return state

    def save(self, state: Mapping[str, Any], identity: str | None = None) -> None:
        """Write ``state`` (tensors, TensorDicts and plain containers) atomically under ``identity``."""
        if self.path is not None:
            save_checkpoint(self.path, {**state, "identity": identity, "fingerprint": self.fingerprint}, self.blocks)

    def delete(self) -> None:
        """Remove the checkpoint and its blocks (a run complete, or started afresh)."""
        if self.path is not None:
            self.path.unlink(missing_ok=True)
            self.blocks.delete()

    def resume(self, trainer: Any, metrics: MetricsCSV, extras: Mapping[str, Any] = {}) -> int:  # noqa: B006
        """Load the checkpoint into ``trainer``, ``metrics`` and each of ``extras`` (name → a part with
        ``load_state_dict``, e.g. the evaluation during training) if there is one; the iteration to start at."""
        state = self.load()
        if state is None:
            return 0
        trainer.load_state_dict(state["trainer"])
        metrics.restore(state["rows"])
        for name, part in extras.items():
            part.load_state_dict(state[name])
        return int(state["iteration"])

    def after(
        self,
        iterations_done: int,
        trainer: Any,
        metrics: MetricsCSV,
        extras: Mapping[str, Any] = {},  # noqa: B006
    ) -> bool:
        """Save if a checkpoint is due after ``iterations_done`` iterations (with each of ``extras``' state); whether
        it was."""
        if not self.due(iterations_done):
            return False
        state = {"trainer": trainer.state_dict(), "rows": metrics.rows, "iteration": iterations_done}
        self.save({**state, **{name: part.state_dict() for name, part in extras.items()}})
        return True
