"""Small shared helpers: broadcasting batched hyperparameters and validating inputs."""

from __future__ import annotations

import math
import socket

import torch
from tensordict import TensorDictBase


def expand_right(x: torch.Tensor, ndim: int) -> torch.Tensor:
    """View ``x`` (batch dims first) with trailing singleton dims so that it has ``ndim`` dims."""
    if x.ndim > ndim:
        raise ValueError(f"cannot broadcast a tensor of shape {tuple(x.shape)} to {ndim} dims.")
    return x.reshape(*x.shape, *([1] * (ndim - x.ndim)))


def zero_entries(values: TensorDictBase, dead: torch.Tensor) -> TensorDictBase:
    """``values`` with every floating-point entry of the ``dead`` batch entries (``[*B]``) set to zero: the harmless
    estimates of an isolated problem (docs/conventions.md §divergence)."""
    if not dead.any():
        return values
    return values.apply(
        lambda v: torch.where(expand_right(dead, v.ndim), torch.zeros_like(v), v) if v.is_floating_point() else v
    )


def as_hyperparameter(
    value: float | torch.Tensor,
    name: str,
    *,
    low: float = 0.0,
    high: float = math.inf,
    low_inclusive: bool = False,
    high_inclusive: bool = False,
    dtype: torch.dtype = torch.float64,
) -> torch.Tensor:
    """A scalar or per-batch hyperparameter as a tensor, checked to lie in its allowed range.

    Raises:
        ValueError: naming ``name``, the allowed range and the offending value(s).
    """
    t = torch.as_tensor(value, dtype=dtype).detach().clone()
    lo_ok = t >= low if low_inclusive else t > low
    hi_ok = t <= high if high_inclusive else t < high
    bad = ~(lo_ok & hi_ok) | torch.isnan(t)
    if bad.any():
        lb = "[" if low_inclusive else "("
        rb = "]" if high_inclusive else ")"
        offending = list(dict.fromkeys(t[bad].flatten().tolist()))[:5]
        raise ValueError(f"{name} must be in {lb}{low}, {high}{rb}, got {offending}.")
    return t


def check_count(value: object, name: str, minimum: int = 1) -> int:
    """An integer ``≥ minimum`` (counts, sizes, horizons); anything else raises a ``ValueError`` naming ``name``."""
    try:
        ok = not isinstance(value, bool) and float(value) == int(value) and int(value) >= minimum  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
    return int(value)  # type: ignore[arg-type]


def check_seeds(seeds: object, name: str = "seeds") -> list[int]:
    """A non-empty list of distinct non-negative integer run numbers."""
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise ValueError(f"{name} must be a list of integers, got {seeds!r}.")
    values = [check_count(s, name, minimum=0) for s in seeds]  # type: ignore[union-attr]
    if not values:
        raise ValueError(f"{name} must be a non-empty list of integers.")
    if len(set(values)) != len(values):
        raise ValueError(f"{name} must be distinct, got {values}.")
    return values


def check_number(
    value: object,
    name: str,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> float:
    """A real number in the given range; anything else (text, NaN, a list) raises a ``ValueError`` naming ``name``."""
    lb, rb = "[" if low_inclusive else "(", "]" if high_inclusive else ")"
    try:
        ok = not isinstance(value, (bool, str, bytes)) and not math.isnan(float(value))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        ok = False
    if ok:
        x = float(value)  # type: ignore[arg-type]
        ok = (x >= low if low_inclusive else x > low) and (x <= high if high_inclusive else x < high)
    if not ok:
        where = "a real number" if math.isinf(low) and math.isinf(high) else f"a number in {lb}{low}, {high}{rb}"
        raise ValueError(f"{name} must be {where}, got {value!r}.")
    return float(value)  # type: ignore[arg-type]


class TrainingDivergedError(FloatingPointError):
    """A non-finite estimate, loss or parameter stopped a run (docs/conventions.md §divergence); what was recorded
    before it is on disk (the message names the file)."""


def unreachable_ray_address(address: str, parameter: str) -> str | None:
    """Why nothing answers at the Ray ``address`` (``host:port``, 3 s TCP connect), or ``None``."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=3.0).close()
    except (OSError, ValueError) as error:
        return (
            f"cannot reach the Ray cluster at {parameter}={address} ({error}); "
            "start it with `ray start --head --port=<port>` or fix the address."
        )
    return None
