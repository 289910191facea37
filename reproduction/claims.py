"""End-of-training results per setting and the paper's result claims, checked against them (docs/reference.md §6).

Each function reads tidy result tables (``metrics.csv`` rows: one per algorithm, setting, seed, iteration) and
returns numbers or Markdown; nothing here runs an experiment. The criteria that turn the paper's words into a
test ("converges", "similar", "comparable", "faster") are stated in :data:`CRITERIA` and printed with the table.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from reproduction.figures import mean_confidence_interval
from torchrl_cmdp.algorithms import algorithms_with
from torchrl_cmdp.io.tables import Table

#: the paper's algorithms: those with a tabular form (sMDPO, GDA, CBP)
PAPER_ALGORITHMS = tuple(algorithms_with("tabular"))

#: The level of the CartPole runs (issue #4 and the README): seed-mean return ≥ 75 with both CVs ≤ 0.
CARTPOLE_LEVEL = 75.0

#: How the paper's words are read (printed under the claims table).
CRITERIA = (
    "*converges at*: the first logged iteration from which the seed-mean OG stays within 0.05·OG₀ of its final "
    "value, OG₀ being its initial seed-mean OG (gridworld); the first iteration whose seed-mean return is ≥ 75 "
    "with both CVs ≤ 0 (CartPole, the README's level). *similar OG*: the three final seed-mean OGs lie within "
    "5% of their mean OG₀ of each other. *satisfies*: final seed-mean CV ≤ 0. *comparable reward*: every final "
    "seed-mean return within 10% of the best. *final*: the mean of the last logged iterations in the window "
    "each table states."
)


def final_per_seed(table: Table, metric: str, window: int = 1) -> np.ndarray:
    """Per seed (ascending), the mean of ``metric`` over its last ``window`` logged iterations."""
    last = np.sort(np.unique(table["iteration"]))[-window:]
    rows = table.where(np.isin(table["iteration"], last))
    seeds = np.unique(rows["seed"])
    return np.asarray([rows[metric][rows["seed"] == s].astype(float).mean() for s in seeds])


def seed_mean_curve(table: Table, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """The logged iterations and the mean of ``metric`` over seeds at each."""
    iterations = np.sort(np.unique(table["iteration"]))
    values = np.asarray([table[metric][table["iteration"] == i].astype(float).mean() for i in iterations])
    return iterations, values


def settled_iteration(table: Table, metric: str = "og", tolerance: float = 0.05) -> int:
    """The first logged iteration from which the seed-mean ``metric`` stays within ``tolerance·|initial|`` of its
    final value."""
    iterations, values = seed_mean_curve(table, metric)
    band = tolerance * abs(values[0])
    outside = np.flatnonzero(np.abs(values - values[-1]) > band)
    return int(iterations[0] if outside.size == 0 else iterations[min(outside[-1] + 1, len(iterations) - 1)])


def first_at_level(table: Table, level: float = CARTPOLE_LEVEL) -> int | None:
    """The first iteration whose seed mean has return ≥ ``level`` and every CV ≤ 0 (``None``: never)."""
    cvs = [c for c in table.names if c.startswith("cv_")]
    for i in np.sort(np.unique(table["iteration"])):
        rows = table.where(table["iteration"] == i)
        if rows["return"].mean() >= level and all(rows[c].mean() <= 0 for c in cvs):
            return int(i)
    return None


def _groups(table: Table, facet: str | None) -> list[tuple[str, object, Table]]:
    out = []
    for algorithm in sorted({str(a) for a in table["algorithm"]}):
        rows = table.where(table["algorithm"].astype(str) == algorithm)
        values = [None] if facet is None else sorted({v.item() for v in np.unique(rows[facet])})
        for value in values:
            out.append((algorithm, value, rows if value is None else rows.where(rows[facet] == value)))
    return out


def results_table(
    table: Table,
    metrics: Sequence[str],
    bounds: Mapping[str, tuple[float, float]],
    facet: str | None = None,
    window: int = 1,
    title: str = "",
) -> str:
    """End-of-training ``metrics`` per algorithm (and ``facet`` value): mean ± 95% CI over seeds, and the fraction
    of seeds whose final values lie in ``bounds`` (Markdown)."""
    head = ["algorithm", *([facet] if facet else []), *metrics, "seeds in bounds"]
    where = ", ".join(f"{n} ∈ [{lo:g}, {hi:g}]" for n, (lo, hi) in bounds.items())
    lines = [f"### {title}", ""] if title else []
    lines += [f"Final = mean of the last {window} logged iteration(s) per seed; bounds: {where}.", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for algorithm, value, rows in _groups(table, facet):
        finals = {m: final_per_seed(rows, m, window) for m in {*metrics, *bounds}}
        ok = np.ones(len(finals[metrics[0]]), dtype=bool)
        for name, (low, high) in bounds.items():
            ok &= (finals[name] >= low) & (finals[name] <= high)
        cells = [algorithm, *([f"{value:g}"] if facet else [])]
        for m in metrics:
            mean, half = mean_confidence_interval(finals[m][:, None])
            cells.append(f"{mean[0]:.4g} ± {half[0]:.2g}")
        cells.append(f"{ok.sum()} / {ok.size}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def final_rows(table: Table, setting: str, metrics: Sequence[str], facet: str | None = None, window: int = 1) -> Table:
    """One tidy row per (algorithm, ``facet`` value, seed) with its final ``metrics`` (``results.csv``)."""
    columns: dict[str, list] = {"setting": [], "algorithm": [], "facet": [], "value": [], "seed": []}
    columns.update({m: [] for m in metrics})
    for algorithm, value, rows in _groups(table, facet):
        seeds = np.unique(rows["seed"])
        finals = {m: final_per_seed(rows, m, window) for m in metrics}
        for i, seed in enumerate(seeds):
            for name, v in (("setting", setting), ("algorithm", algorithm), ("facet", facet or ""),
                            ("value", "" if value is None else value), ("seed", int(seed))):  # fmt: skip
                columns[name].append(v)
            for m in metrics:
                columns[m].append(float(finals[m][i]))
    return Table(columns)


@dataclass(frozen=True)
class Claim:
    """One claim of the paper's experiments section, our evidence, and whether it is reproduced."""

    setting: str
    claim: str
    evidence: str
    reproduced: bool


def _tabular_claims(setting: str, table: Table, facet: str) -> list[Claim]:
    """§5.1: "sMDPO converges later than the two other algorithms, however, they all converge to the similar
    optimality gap value, and in most cases satisfy the constraint"."""
    settled, initial_og, final_og, satisfied = {}, {}, {}, []
    for algorithm, value, rows in _groups(table, facet):
        settled[algorithm, value] = settled_iteration(rows)
        initial_og[algorithm, value] = seed_mean_curve(rows, "og")[1][0]
        final_og[algorithm, value] = final_per_seed(rows, "og").mean()
        satisfied.append(final_per_seed(rows, "cv").mean() <= 0)
    values = sorted({v for _, v in settled})
    later = [v for v in values if all(settled["smdpo", v] > settled[a, v] for a in ("gda", "cbp"))]
    name = {"gamma": "γ", "n_samples": "n"}[facet]
    at = "; ".join(f"{name} = {v:g}: " + ", ".join(f"{a} {settled[a, v]}" for a in PAPER_ALGORITHMS) for v in values)
    band = {v: 0.05 * np.mean([abs(initial_og[a, v]) for a in PAPER_ALGORITHMS]) for v in values}
    spread = {
        v: max(final_og[a, v] for a in PAPER_ALGORITHMS) - min(final_og[a, v] for a in PAPER_ALGORITHMS) for v in values
    }
    similar = [v for v in values if spread[v] <= band[v]]
    return [
        Claim(
            setting,
            "sMDPO converges later than GDA and CBP",
            f"converges at ({at}); later in {len(later)} of {len(values)} settings",
            len(later) == len(values),
        ),
        Claim(
            setting,
            "all three converge to a similar OG",
            "final OG spread (max − min) vs 5% of OG₀: "
            + ", ".join(f"{spread[v]:.3g} vs {band[v]:.3g} ({name} = {v:g})" for v in values),
            len(similar) == len(values),
        ),
        Claim(
            setting,
            "in most cases they satisfy the constraint",
            f"final seed-mean CV ≤ 0 in {sum(satisfied)} of {len(satisfied)} (algorithm, {name}) cases",
            sum(satisfied) > len(satisfied) / 2,
        ),
    ]


def _cartpole_claims(table: Table, window: int) -> list[Claim]:
    """§5.2: "All three algorithms satisfy the constraints, achieve comparable reward, but sMDPO converges faster
    than the other two"."""
    final, first, cvs = {}, {}, [c for c in table.names if c.startswith("cv_")]
    for algorithm, _, rows in _groups(table, None):
        final[algorithm] = {m: final_per_seed(rows, m, window).mean() for m in ("return", *cvs)}
        first[algorithm] = first_at_level(rows)
    ok = {a: all(final[a][c] <= 0 for c in cvs) for a in final}
    best = max(f["return"] for f in final.values())
    never = 10**9
    rank = {a: never if first[a] is None else first[a] for a in first}
    return [
        Claim(
            "CartPole",
            "all three algorithms satisfy both constraints",
            "; ".join(f"{a}: " + " / ".join(f"{final[a][c]:+.2f}" for c in cvs) for a in final) + " (final CVs)",
            all(ok.values()),
        ),
        Claim(
            "CartPole",
            "they achieve comparable reward",
            ", ".join(f"{a} {final[a]['return']:.1f}" for a in final) + " (final return)",
            all(f["return"] >= 0.9 * best for f in final.values()),
        ),
        Claim(
            "CartPole",
            "sMDPO converges faster than GDA and CBP",
            "first at the level: " + ", ".join(f"{a} {first[a] if first[a] is not None else 'never'}" for a in first),
            rank["smdpo"] < never and all(rank["smdpo"] < rank[a] for a in rank if a != "smdpo"),
        ),
    ]


def _ablation_claims(table: Table) -> list[Claim]:
    """§5.3: "increasing the number of inner loops improves the performance of sMDPO in tabular
    parametrization"."""
    etas = sorted({float(v) for v in table["eta"]})
    steps = sorted({int(v) for v in table["inner_steps"]})
    final = {
        (eta, m): final_per_seed(table.where((table["eta"] == eta) & (table["inner_steps"] == m)), "og").mean()
        for eta in etas
        for m in steps
    }
    pairs = list(zip(steps, steps[1:], strict=False))
    improving = [eta for eta in etas if all(final[eta, a] >= final[eta, b] for a, b in pairs)]
    evidence = "; ".join(f"η = {eta:g}: " + " → ".join(f"{final[eta, m]:.3g}" for m in steps) for eta in etas)
    return [
        Claim(
            "ablation (model-based, γ = 0.9)",
            "more inner steps m improve sMDPO",
            f"final OG for m = {' → '.join(map(str, steps))}: {evidence}; non-increasing for "
            f"{len(improving)} of {len(etas)} η",
            len(improving) == len(etas),
        )
    ]


def paper_claims(
    model_based: Table, model_free: Table, cartpole: Table, ablation: Table, cartpole_window: int
) -> list[Claim]:
    """Every result claim of the paper's experiments section (§5.1–5.3), checked on our runs."""
    return [
        *_tabular_claims("model-based gridworld", model_based, "gamma"),
        *_tabular_claims("model-free gridworld", model_free, "n_samples"),
        *_cartpole_claims(cartpole, cartpole_window),
        *_ablation_claims(ablation),
    ]


def claims_table(claims: Sequence[Claim]) -> str:
    """The claims as a Markdown table, with the criteria they were checked by."""
    lines = ["| setting | the paper's claim | our evidence | |", "|---|---|---|---|"]
    for c in claims:
        lines.append(
            f"| {c.setting} | {c.claim} | {c.evidence} | {'reproduced' if c.reproduced else '**not reproduced**'} |"
        )
    return "\n".join([*lines, "", CRITERIA]) + "\n"
