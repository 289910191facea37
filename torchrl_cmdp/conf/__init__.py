"""The algorithms' presets shipped with the package (``hyperparameters/``): the paper's tables and the neural
presets, the one source of every algorithm default — the recipes compose them (``hyperparameters@algorithm``), the
Python API reads them with :func:`hyperparameter_defaults`."""

from __future__ import annotations

from functools import cache
from importlib.resources import files
from typing import Any


@cache
def _load(name: str) -> dict[str, Any]:
    import yaml

    path = files(__name__) / "hyperparameters" / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"no hyperparameter table {name!r} in torchrl_cmdp/conf/hyperparameters.")
    return dict(yaml.safe_load(path.read_text()))


def hyperparameter_defaults(name: str) -> dict[str, Any]:
    """The defaults in ``torchrl_cmdp/conf/hyperparameters/<name>.yaml`` (e.g. ``"gridworld_smdpo_exact"``,
    ``"cartpole_gda"``), a fresh dict."""
    return dict(_load(name))
