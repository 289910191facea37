"""The policy file of a run directory, ``policy.pt`` (and ``best_policy.pt``): one format for every recipe
(docs/conventions.md §policy files).

A policy file is a plain dict of tensors and containers, loadable with ``torch.load(weights_only=True)``::

    {"format": "torchrl_cmdp.policy", "version": 1,
     "kind": "neural" | "linear" | "tabular",
     "seeds": [1, 2, 3],          # the run numbers, in the order of the stacked parameters' leading dim
     "iteration": 125,            # the iterations trained (per seed for a best policy: a list)
     "config": {...},             # what rebuilds the actor and the env (env settings, network, action spec)
     "state": {...},              # the parameters: "actor", "observation_norm" (loc, scale) or None, "multiplier"
     "fingerprint": "…"}          # the run's fingerprint (docs/conventions.md §fingerprint)

:func:`save_policy` writes it atomically; :func:`read_policy` reads it and refuses, in one line, a file that is
missing, of another format or not ours. Rebuilding a TorchRL module from it is ``torchrl_cmdp.deploy.load_policy``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from torchrl_cmdp.io.checkpoint import load_checkpoint, save_checkpoint

POLICY_FORMAT = "torchrl_cmdp.policy"
POLICY_VERSION = 1
PolicyKind = Literal["neural", "linear", "tabular"]
_KINDS = ("neural", "linear", "tabular")


class PolicyFileError(ValueError):
    """A run directory has no readable policy file of this format: the message names the file and what is missing."""


def save_policy(
    path: str | os.PathLike,
    *,
    kind: PolicyKind,
    seeds: Sequence[int],
    state: Mapping[str, Any],
    config: Mapping[str, Any],
    iteration: int | Sequence[int],
    fingerprint: str | None = None,
) -> Path:
    """Write a policy file atomically (a reader never sees half of one, and a kill mid-write keeps the old one)."""
    if kind not in _KINDS:
        raise ValueError(f"kind must be one of {_KINDS}, got {kind!r}.")
    record = {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "kind": kind,
        "seeds": [int(s) for s in seeds],
        "iteration": int(iteration) if isinstance(iteration, int) else [int(i) for i in iteration],
        "config": dict(config),
        "state": dict(state),
        "fingerprint": fingerprint,
    }
    save_checkpoint(path, record)
    return Path(path)


def read_policy(path: str | os.PathLike, kind: PolicyKind | None = None) -> dict[str, Any]:
    """The policy file at ``path`` (``kind``: the kind it must be).

    Raises:
        PolicyFileError: no such file (e.g. a run from before policies were saved), a file of another format or
            version, or of another kind; one line naming the file.
    """
    path = Path(path)
    if not path.is_file():
        found = sorted(p.name for p in path.parent.glob("*")) if path.parent.is_dir() else None
        where = "the directory does not exist" if found is None else f"it holds {', '.join(found) or 'nothing'}"
        raise PolicyFileError(
            f"{path} does not exist ({where}): this run saved no policy (runs made before policy files existed keep "
            "none; train again to get one)."
        )
    record = load_checkpoint(path)
    if not isinstance(record, dict) or record.get("format") != POLICY_FORMAT:
        raise PolicyFileError(
            f"{path} is not a torchrl_cmdp policy file (no 'format': {POLICY_FORMAT!r} entry; an older run's "
            "policy.pt holds bare parameters: train again to get a loadable policy)."
        )
    if record.get("version") != POLICY_VERSION:
        raise PolicyFileError(
            f"{path} is a policy file of version {record.get('version')}; this torchrl_cmdp reads version "
            f"{POLICY_VERSION}."
        )
    if kind is not None and record["kind"] != kind:
        raise PolicyFileError(f"{path} holds a {record['kind']} policy; a {kind} policy is needed here.")
    return record
