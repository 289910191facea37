"""The paper's figures from tidy ``metrics.csv`` tables (mean and 95% CI over seeds).

Command line (the paper's Figure 1 or 2 from any number of gridworld runs, Figure 3 from CartPole runs)::

    python -m reproduction.figures outputs/gridworld/exact/*/*/metrics.csv --out figure1.png
    python -m reproduction.figures outputs/gridworld/td/*/*/metrics.csv --facet n_samples --out figure2.png
    python -m reproduction.figures outputs/cartpole/*/*/metrics.csv --out figure3.png
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import stats

from torchrl_cmdp.io.tables import Table

#: Columns that are not hyperparameters.
_RESERVED = {"algorithm", "estimator", "gamma", "seed", "iteration"}
_METRIC_PREFIXES = (
    "og",
    "cv",
    "lam",
    "j_r",
    "j_c",
    "return",
    "episode_length",
    "episode_return",
    "episode_cost",
    "episodes",
    "frames",
    "cost_estimate",
    "entropy",
    "seconds",
    "loss",
    "kl_approx",
    "epochs_run",
    "env",
    "cpu_seconds",
    "eval_seconds",
    "raw_seconds_per_1e6",
    "alpha",
    "actor_entropy",
    "cost_action_value",
)
_COLORS = {"smdpo": "tab:blue", "gda": "tab:orange", "cbp": "tab:green"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, axes, out: str | Path) -> Path:
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    _pyplot().close(fig)
    return out


def mean_confidence_interval(values: np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Mean over axis 0 and the half-width of its Student-t confidence interval (0 for a single seed)."""
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[0]
    mean = values.mean(0)
    if n < 2:
        return mean, np.zeros_like(mean)
    sem = values.std(0, ddof=1) / np.sqrt(n)
    return mean, sem * stats.t.ppf(0.5 + confidence / 2, n - 1)


def hyperparameter_columns(table: Table) -> list[str]:
    """The columns that tell configurations apart: every column but the reserved and the metric ones."""
    return [
        n
        for n in table.names
        if n not in _RESERVED and not any(n == p or n.startswith(p + "_") for p in _METRIC_PREFIXES)
    ]


def curves(
    table: Table, metric: str, running_average: bool = False, facet: str = "gamma"
) -> dict[tuple, tuple[np.ndarray, ...]]:
    """``{(facet value, label): (iterations, mean, half_width)}`` of ``metric`` over seeds.

    ``label`` is the algorithm plus every other hyperparameter that varies within it. With ``running_average``
    the metric is first replaced by its running mean over the logged iterations, per seed.
    """
    hp_cols = [c for c in hyperparameter_columns(table) if c != facet]
    out = {}
    facets = table[facet] if facet in table else np.zeros(len(table))
    for value in np.unique(facets):
        for algorithm in np.unique(table["algorithm"].astype(str)):
            sub = table.where((facets == value) & (table["algorithm"].astype(str) == algorithm))
            if len(sub) == 0:
                continue
            varying = [c for c in hp_cols if len({str(v) for v in sub[c]}) > 1]
            keys = [tuple(str(sub[c][i]) for c in varying) for i in range(len(sub))]
            for key in sorted(set(keys)):
                rows = sub.where(np.asarray([k == key for k in keys]))
                seeds = np.unique(rows["seed"])
                iterations = np.unique(rows["iteration"])
                grid = np.full((len(seeds), len(iterations)), np.nan)
                grid[np.searchsorted(seeds, rows["seed"]), np.searchsorted(iterations, rows["iteration"])] = rows[
                    metric
                ].astype(np.float64)
                if running_average:
                    grid = np.cumsum(grid, 1) / np.arange(1, grid.shape[1] + 1)
                mean, half = mean_confidence_interval(grid)
                label = algorithm + "".join(f", {c}={v}" for c, v in zip(varying, key, strict=True))
                out[(float(value), label)] = (iterations, mean, half)
    return out


_FACET_NAMES = {"gamma": "γ", "n_samples": "n"}


def gridworld_figure(tables: Sequence[Table], out: str | Path, sample_every: int = 100, facet: str = "gamma") -> Path:
    """The paper's Figures 1 and 2: OG and CV against iteration (last iterate, sampled every ``sample_every``
    iterations as the reference code plots them) plus running-average OG and CV; mean ± 95% CI over seeds.

    One row per value of ``facet``: ``"gamma"`` (Figure 1) or ``"n_samples"`` (Figure 2, model-free runs).
    """
    plt = _pyplot()
    table = Table.concat(tables)
    cv = "cv" if "cv" in table else "cv_0"
    panels = [
        ("og", False, "OG (last iterate)"),
        (cv, False, "CV (last iterate)"),
        ("og", True, "OG (running average)"),
        (cv, True, "CV (running average)"),
    ]
    data = [curves(table, metric, running, facet) for metric, running, _ in panels]
    values = sorted({g for d in data for g, _ in d})
    if not values:
        raise ValueError("no rows to plot: the metrics tables are empty.")
    fig, axes = plt.subplots(len(values), len(panels), figsize=(4.2 * len(panels), 3.4 * len(values)), squeeze=False)
    for row, value in enumerate(values):
        for col, ((_, running, title), series) in enumerate(zip(panels, data, strict=True)):
            ax = axes[row, col]
            for (g, label), (it, mean, half) in series.items():
                if g != value:
                    continue
                keep = slice(None) if running else (it % sample_every == 0) | (it == it.max())
                color = _COLORS.get(label.split(",")[0])
                ax.plot(
                    it[keep],
                    mean[keep],
                    label=label,
                    color=color,
                    marker=None if running else "o",
                    markersize=3,
                )
                ax.fill_between(it[keep], (mean - half)[keep], (mean + half)[keep], alpha=0.2, color=color)
            ax.axhline(0.0, color="black", linewidth=0.6, linestyle="--")
            ax.set_title(f"{title}, {_FACET_NAMES.get(facet, facet)} = {value:g}")
            ax.set_xlabel("iteration")
            ax.grid(alpha=0.3)
    return _save(fig, axes, out)


def cartpole_figure(tables: Sequence[Table], out: str | Path) -> Path:
    """The paper's Figure 3: Monte-Carlo return, CV₁ and CV₂ against iteration; mean ± 95% CI over seeds."""
    plt = _pyplot()
    table = Table.concat(tables)
    panels = [("return", "return"), ("cv_0", "CV₁ (position)"), ("cv_1", "CV₂ (angle)")]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.4 * len(panels), 3.4), squeeze=False)
    for ax, (metric, title) in zip(axes[0], panels, strict=True):
        for (_, label), (it, mean, half) in curves(table, metric, facet="").items():
            color = _COLORS.get(label.split(",")[0])
            ax.plot(it, mean, label=label, color=color)
            ax.fill_between(it, mean - half, mean + half, alpha=0.2, color=color)
        if metric == "return":
            ax.axhline((1 - 0.99**200) / 0.01, color="black", linewidth=0.6, linestyle=":", label="max 86.6")
        else:
            ax.axhline(0.0, color="black", linewidth=0.6, linestyle="--")
        ax.set_title(title)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    return _save(fig, axes, out)


def learning_curves(paths: str | Path | Sequence[str | Path], out: str | Path, budgets: Sequence[float]) -> Path:
    """Neural runs: return, episode return, each episode cost (its budget dashed) and λ against env steps;
    mean ± 95% CI over seeds, one line per algorithm."""
    plt = _pyplot()
    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    table = Table.concat([Table.read_csv(p) for p in paths])
    K = len(budgets)
    panels = [("return", "discounted return"), ("episode_return", "episode return")]
    panels += [(f"episode_cost_{k}", f"episode cost {k}") for k in range(K)]
    panels += [(f"lam_{k}", f"λ_{k}") for k in range(K)]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.2), squeeze=False)
    frames_per_iteration = {
        str(a): float(np.max(table.where(table["algorithm"].astype(str) == str(a))["frames"]))
        / (1 + float(np.max(table.where(table["algorithm"].astype(str) == str(a))["iteration"])))
        for a in np.unique(table["algorithm"].astype(str))
    }
    for ax, (metric, title) in zip(axes[0], panels, strict=True):
        for (_, label), (it, mean, half) in curves(table, metric, facet="").items():
            algorithm = label.split(",")[0]
            steps = (it + 1) * frames_per_iteration[algorithm]
            ax.plot(steps, mean, label=label)
            ax.fill_between(steps, mean - half, mean + half, alpha=0.2)
        if metric.startswith("episode_cost_"):
            ax.axhline(budgets[int(metric.rsplit("_", 1)[1])], color="black", linewidth=0.8, linestyle="--")
        ax.set_title(title)
        ax.set_xlabel("env steps per seed")  # the rows' frames: a seed's own steps
        ax.grid(alpha=0.3)
    return _save(fig, axes, out)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description="The paper's Figure 1 or 2 from gridworld metrics.csv files, Figure 3 from CartPole ones."
    )
    parser.add_argument("metrics", nargs="+", type=Path, help="one or more metrics.csv files")
    parser.add_argument("--out", type=Path, default=Path("figure1.png"), help="output PNG (default figure1.png)")
    parser.add_argument("--sample-every", type=int, default=100, help="last-iterate sampling (default 100)")
    parser.add_argument(
        "--facet", default="gamma", help="column giving one row of panels per value: gamma (Fig. 1), n_samples (Fig. 2)"
    )
    args = parser.parse_args(argv)
    missing = [str(p) for p in args.metrics if not p.is_file()]
    if missing:
        parser.error(f"no such metrics file(s): {missing}")
    if args.sample_every < 1:
        parser.error(f"--sample-every must be >= 1, got {args.sample_every}")
    tables = [Table.read_csv(p) for p in args.metrics]
    if all("return" in t for t in tables):  # CartPole runs: the paper's Figure 3
        print(f"wrote {cartpole_figure(tables, args.out)}")
        return
    if not any(args.facet in t for t in tables):
        parser.error(f"--facet {args.facet!r} is not a column of these metrics files")
    path = gridworld_figure(tables, args.out, args.sample_every, args.facet)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
