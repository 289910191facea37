"""Feasibility-aware selection of hyperparameters from a sweep's tidy results (docs/reference.md §1, seed §5).

* gridworld: among configurations with ``CV ∈ [−0.25, 0]``, the least ``OG``;
* CartPole: the largest return with both ``CV ∈ [−6, 0]``.

Each configuration is scored by its metrics at the end of training (the mean of the last ``window`` logged
iterations per seed), averaged over seeds. Ties are broken by the configuration's order (sorted hyperparameter
values), so the choice is deterministic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from reproduction.figures import hyperparameter_columns, mean_confidence_interval
from torchrl_cmdp.io.tables import Table


@dataclass(frozen=True)
class SelectionRule:
    """``objective`` to minimise (or maximise) among configurations whose ``bounds`` all hold."""

    objective: str
    maximize: bool
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    window: int = 1

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window}.")
        for name, (low, high) in self.bounds.items():
            if not low <= high:
                raise ValueError(f"bounds[{name!r}] needs low <= high, got ({low}, {high}).")


GRIDWORLD_RULE = SelectionRule("og", maximize=False, bounds={"cv": (-0.25, 0.0)})
CARTPOLE_RULE = SelectionRule("return", maximize=True, bounds={"cv_0": (-6.0, 0.0), "cv_1": (-6.0, 0.0)})


@dataclass
class Selection:
    """The chosen configuration of one algorithm (``None`` when no configuration is feasible)."""

    algorithm: str
    config: dict[str, object] | None
    metrics: dict[str, tuple[float, float]]  # name → (mean, 95% CI half-width) over seeds
    feasible_fraction: float
    n_configs: int
    n_feasible: int


def _scores(table: Table, rule: SelectionRule, hp_cols: list[str]) -> list[tuple[tuple, dict[str, np.ndarray]]]:
    """Per configuration: its key and the per-seed end-of-training value of every metric of the rule."""
    metrics = [rule.objective, *rule.bounds]
    missing = [m for m in metrics if m not in table]
    if missing:
        raise ValueError(f"the results have no column(s) {missing} needed by the selection rule.")
    keys = [tuple(str(table[c][i]) for c in hp_cols) for i in range(len(table))]
    out = []
    for key in sorted(set(keys)):
        rows = table.where(np.asarray([k == key for k in keys]))
        last = np.sort(np.unique(rows["iteration"]))[-rule.window :]
        rows = rows.where(np.isin(rows["iteration"], last))
        seeds = np.unique(rows["seed"])
        per_seed = {m: np.asarray([rows[m][rows["seed"] == s].astype(float).mean() for s in seeds]) for m in metrics}
        out.append((key, per_seed))
    return out


def select(table: Table, rule: SelectionRule) -> list[Selection]:
    """One :class:`Selection` per algorithm in ``table`` (a concatenation of ``metrics.csv`` files)."""
    if len(table) == 0:
        return []
    hp_cols = [c for c in hyperparameter_columns(table) if c not in ("n_samples",)]
    selections = []
    for algorithm in sorted({str(a) for a in table["algorithm"]}):
        sub = table.where(table["algorithm"].astype(str) == algorithm)
        cols = [c for c in hp_cols if any(str(v) != "" for v in sub[c])]
        scored = _scores(sub, rule, cols)

        def feasible(per_seed: dict[str, np.ndarray]) -> np.ndarray:
            ok = np.ones(len(per_seed[rule.objective]), dtype=bool)
            for name, (low, high) in rule.bounds.items():
                ok &= (per_seed[name] >= low) & (per_seed[name] <= high)
            return ok

        def mean_in_bounds(per_seed: dict[str, np.ndarray]) -> bool:
            return all(low <= per_seed[n].mean() <= high for n, (low, high) in rule.bounds.items())

        candidates = [(key, ps) for key, ps in scored if mean_in_bounds(ps)]
        if not candidates:
            selections.append(Selection(algorithm, None, {}, 0.0, len(scored), 0))
            continue
        sign = -1.0 if rule.maximize else 1.0
        best_key, best = min(candidates, key=lambda kp: sign * kp[1][rule.objective].mean())  # first on ties
        metrics = {}
        for m, values in best.items():
            mean, half = mean_confidence_interval(values[:, None])
            metrics[m] = (float(mean[0]), float(half[0]))
        selections.append(
            Selection(
                algorithm,
                dict(zip(cols, best_key, strict=True)),
                metrics,
                float(feasible(best).mean()),
                len(scored),
                len(candidates),
            )
        )
    return selections


def markdown_table(selections: Sequence[Selection], rule: SelectionRule, title: str = "") -> str:
    """The chosen hyperparameters with their metrics (mean ± 95% CI over seeds) as a Markdown table."""
    metrics = [rule.objective, *rule.bounds]
    bounds = ", ".join(f"{n} ∈ [{lo:g}, {hi:g}]" for n, (lo, hi) in rule.bounds.items())
    goal = "largest" if rule.maximize else "least"
    lines = [f"### {title}" if title else "", "", f"Rule: {goal} `{rule.objective}` with {bounds}.", ""]
    header = ["algorithm", "hyperparameters", *metrics, "feasible seeds", "feasible configs"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for s in selections:
        if s.config is None:
            cells = [s.algorithm, "**no feasible configuration**", *["–"] * len(metrics), "–", f"0 / {s.n_configs}"]
        else:
            hp = ", ".join(f"{k}={v}" for k, v in s.config.items())
            cells = [
                s.algorithm,
                hp,
                *[f"{s.metrics[m][0]:.4g} ± {s.metrics[m][1]:.2g}" for m in metrics],
                f"{100 * s.feasible_fraction:.0f}%",
                f"{s.n_feasible} / {s.n_configs}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines).strip() + "\n"
