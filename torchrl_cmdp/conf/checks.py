"""The allowed values of a configuration's settings, declared once per setting and checked before any work
(docs/conventions.md §bad input): a bad value is one line naming the setting, the allowed range and the value.

A schema maps dotted setting names (``"primal.eta"``) to rules; :func:`check_settings` walks a nested configuration
and checks every setting the schema names (the others are left to the code that reads them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any


class Rule:
    """One setting's allowed values: :meth:`problem` is ``None`` for a good value, else what is allowed."""

    def problem(self, value: Any) -> str | None:
        raise NotImplementedError


def _real(value: Any) -> float | None:
    """``value`` as a real number (``None``: a bool, text, a list, or nothing numeric)."""
    if isinstance(value, (bool, str, bytes)) or isinstance(value, (Sequence, Mapping)):
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


@dataclass(frozen=True)
class Number(Rule):
    """A real number in ``low … high`` (each end open or closed), finite unless ``finite=False`` (then ``inf`` is
    allowed where the range reaches it, e.g. an uncapped multiplier)."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    finite: bool = True

    def problem(self, value: Any) -> str | None:
        x = _real(value)
        ok = x is not None and (math.isfinite(x) or (not self.finite and not math.isnan(x)))
        if ok:
            ok = (x > self.low if self.low_open else x >= self.low) and (
                x < self.high if self.high_open else x <= self.high
            )
        if ok:
            return None
        if math.isinf(self.high):
            kind = "a finite number" if self.finite else "a number (inf allowed)"
            return f"{kind} {'>' if self.low_open else '>='} {self.low:g}"
        lo, hi = "(" if self.low_open else "[", ")" if self.high_open else "]"
        return f"a finite number in {lo}{self.low:g}, {self.high:g}{hi}"


def Positive() -> Number:  # noqa: N802 - a rule's name, as the other rules
    return Number(0.0, low_open=True)


def NonNegative() -> Number:  # noqa: N802
    return Number(0.0)


@dataclass(frozen=True)
class Count(Rule):
    """An integer ``≥ minimum``."""

    minimum: int = 1

    def problem(self, value: Any) -> str | None:
        x = _real(value)
        if x is not None and math.isfinite(x) and x == int(x) and int(x) >= self.minimum:
            return None
        return f"an integer >= {self.minimum}"


@dataclass(frozen=True)
class Choice(Rule):
    """One of ``options``."""

    options: tuple[Any, ...]

    def problem(self, value: Any) -> str | None:
        plain = isinstance(value, str) or not isinstance(value, (Sequence, Mapping))
        if plain and not isinstance(value, float) and value in self.options:
            return None
        return f"one of {list(self.options)}"


@dataclass(frozen=True)
class Flag(Rule):
    """``true`` or ``false``."""

    def problem(self, value: Any) -> str | None:
        return None if isinstance(value, bool) else "true or false"


@dataclass(frozen=True)
class Optional(Rule):
    """``null`` or what ``rule`` allows."""

    rule: Rule

    def problem(self, value: Any) -> str | None:
        if value is None:
            return None
        inner = self.rule.problem(value)
        return None if inner is None else f"null or {inner}"


@dataclass(frozen=True)
class ListOf(Rule):
    """A non-empty list whose every entry ``rule`` allows."""

    rule: Rule

    def problem(self, value: Any) -> str | None:
        entries_ok = (
            isinstance(value, Sequence)
            and not isinstance(value, (str, bytes))
            and len(value) > 0
            and all(self.rule.problem(v) is None for v in value)
        )
        return None if entries_ok else f"a non-empty list, each {self.rule.problem(math.nan)}"


def flatten_sections(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"dual": {"lr": 0.1}, "eta": 1}`` → ``{"dual.lr": 0.1, "eta": 1}``: a configuration's leaves by their
    dotted names (the names of a schema's settings, a sweep's grid axes and its metrics columns)."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        flat.update(flatten_sections(value, name + ".") if isinstance(value, Mapping) else {name: value})
    return flat


def check_settings(
    values: Mapping[str, Any], schema: Mapping[str, Rule], prefix: str = "", required: Sequence[str] = ()
) -> None:
    """Check every setting of ``values`` (nested) that ``schema`` names, and that each of ``required`` is present;
    raise ``ValueError`` naming the first bad one as ``<prefix><name>``, with what is allowed and the value."""
    leaves = flatten_sections(values)
    for name in required:
        if name not in leaves:
            raise ValueError(f"{prefix}{name} is missing: it must be {schema[name].problem(object())}.")
    for name, rule in schema.items():
        if name in leaves:
            problem = rule.problem(leaves[name])
            if problem is not None:
                raise ValueError(f"{prefix}{name} must be {problem}, got {leaves[name]!r}.")
