"""Atomic file writes with ordinary permissions, marked blocks of text files, and content hashes
(docs/conventions.md, run directories and the store).

Every result file is written to a temporary file beside its destination and renamed over it, so a reader never
sees half a file. ``tempfile.mkstemp`` creates files with mode 0600; results are given the mode the process's
umask allows (0644 under the usual 022), like every other file a run writes, so that they can be read on shared
cluster file systems.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO


def default_file_mode() -> int:
    """``0o666`` minus the process's umask: the mode ``open(path, "w")`` would give a new file."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(path: str | os.PathLike, write: Callable[[IO], None], binary: bool = False) -> Path:
    """Call ``write(f)`` on a temporary file beside ``path``, then rename it over ``path`` (mode as ``open``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as f:
            write(f)
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_block(path: str | os.PathLike, name: str, text: str) -> Path:
    """Replace the text between ``<!-- name -->`` and ``<!-- /name -->`` in ``path`` by ``text``, keeping the rest of
    the file as it is (atomically); a missing file is created holding the block alone. What a script writes into a
    results file or the README is its block, and what was written beside it by hand stays.

    Raises:
        ValueError: the file exists without both markers, in that order (nothing is written).
    """
    path = Path(path)
    start, end = f"<!-- {name} -->", f"<!-- /{name} -->"
    block = "\n".join((start, text.rstrip("\n"), end))
    if not path.exists():
        return atomic_write(path, lambda f: f.write(block + "\n"))
    current = path.read_text()
    head, found, rest = current.partition(start)
    if not found or end not in rest:
        raise ValueError(f"{path} has no {start} … {end} block: mark the part that is written there.")
    tail = rest.split(end, 1)[1]
    return atomic_write(path, lambda f: f.write(head + block + tail))


def sha256_of(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def first_line(error: BaseException, limit: int = 160) -> str:
    """The first line of ``error``'s message (its type's name when it has none), at most ``limit`` characters: what a
    one-line error message of ours quotes of a library's longer one (a damaged file, a renderer's failure)."""
    text = str(error).strip()
    return (text.splitlines()[0] if text else type(error).__name__)[:limit]
