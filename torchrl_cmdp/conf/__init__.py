"""The algorithms' presets shipped with the package (``hyperparameters/``): the paper's tables and the neural
presets, the one source of every algorithm default — the recipes compose them (``hyperparameters@algorithm``), the
Python API reads them with :func:`hyperparameter_defaults`."""

from __future__ import annotations

from functools import cache
from importlib.resources import files
from typing import Any


@cache
def _load(name: str) -> dict[str, Any]:
    """A table with its defaults list resolved as Hydra resolves it: the tables it lists, in order, then its own
    entries (``_self_``, last unless placed), each merged into the one before section by section."""
    import yaml

    path = files(__name__) / "hyperparameters" / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"no hyperparameter table {name!r} in torchrl_cmdp/conf/hyperparameters.")
    own = dict(yaml.safe_load(path.read_text()))
    parts = own.pop("defaults", [])
    table: dict[str, Any] = {}
    for part in parts if "_self_" in parts else [*parts, "_self_"]:
        table = _merged(table, own if part == "_self_" else _load(part))
    return table


def _merged(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in update.items():
        both = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = _merged(out[key], value) if both else value
    return out


def hyperparameter_defaults(name: str) -> dict[str, Any]:
    """The defaults in ``torchrl_cmdp/conf/hyperparameters/<name>.yaml`` (e.g. ``"gridworld_smdpo_exact"``,
    ``"cartpole_gda"``; a neural preset merged into ``neural_base``), a fresh copy."""
    import copy

    return copy.deepcopy(_load(name))
