"""Tidy tables: named columns of equal length, written to and read from CSV (atomically)."""

from __future__ import annotations

import csv
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from torchrl_cmdp.io.files import atomic_write


class Table:
    """A column-oriented table: ``{name: 1-D numpy array}``, all of one length.

    Numeric columns are float/int arrays; text columns are object arrays. A CSV written by
    :meth:`write_csv` reads back with :meth:`read_csv` to the same values (floats at full precision).
    """

    def __init__(self, columns: Mapping[str, Iterable]) -> None:
        self.columns = {k: np.asarray(v) if not isinstance(v, np.ndarray) else v for k, v in columns.items()}
        lengths = {len(v) for v in self.columns.values()}
        if len(lengths) > 1:
            raise ValueError(f"columns have different lengths: { {k: len(v) for k, v in self.columns.items()} }")

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    @property
    def names(self) -> list[str]:
        return list(self.columns)

    def where(self, mask: np.ndarray) -> Table:
        """The rows where ``mask`` is true."""
        return Table({k: v[mask] for k, v in self.columns.items()})

    @classmethod
    def concat(cls, tables: Iterable[Table]) -> Table:
        """Stack tables row-wise; a column missing from a table is filled with empty values."""
        tables = [t for t in tables if t.columns]
        if not tables:
            return cls({})
        names: list[str] = []
        for t in tables:
            names += [n for n in t.names if n not in names]
        out = {}
        for n in names:
            parts = [t[n] if n in t else np.full(len(t), "", dtype=object) for t in tables]
            if any(p.dtype == object for p in parts):
                parts = [p.astype(object) for p in parts]
            out[n] = np.concatenate(parts)
        return cls(out)

    def write_csv(self, path: str | os.PathLike) -> Path:
        """Write atomically: to a temporary file beside ``path``, then rename over it."""

        def write(f) -> None:
            writer = csv.writer(f)
            writer.writerow(self.names)
            writer.writerows(zip(*(v.tolist() for v in self.columns.values()), strict=True))

        return atomic_write(path, write)

    @classmethod
    def read_csv(cls, path: str | os.PathLike) -> Table:
        """Read a CSV; columns whose every value parses as a number become numeric arrays."""
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader)
            rows = list(reader)
        columns = {}
        for j, name in enumerate(header):
            values = [row[j] if j < len(row) else "" for row in rows]
            columns[name] = _parse_column(values)
        return cls(columns)


def _parse_column(values: list[str]) -> np.ndarray:
    try:
        ints = np.asarray([int(v) for v in values], dtype=np.int64)
        return ints
    except ValueError:
        pass
    try:
        return np.asarray([float(v) for v in values], dtype=np.float64)
    except ValueError:
        return np.asarray(values, dtype=object)
