import sys
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from profile_safe_velocity import _code, _parts  # noqa: E402


def outer() -> None: ...


def inner() -> None: ...


def never_called() -> None: ...


def test_profile_parts_subtract_the_parts_inside_and_leave_the_rest_as_other():
    # cProfile's stats: key → (primitive calls, calls, own time, cumulative time, callers)
    stats = SimpleNamespace(stats={_code(outer): (1, 1, 0.5, 3.0, {}), _code(inner): (2, 2, 2.0, 2.0, {})})
    parts = {"outer": (outer, ("inner",)), "inner": (inner, ()), "absent": (never_called, ())}
    assert _parts(stats, parts, total=4.0) == [("outer", 1.0), ("inner", 2.0), ("absent", 0.0), ("other", 1.0)]
