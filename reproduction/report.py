"""The paper's tables and figures in one report: run (or reuse) the sweeps, select, aggregate, plot.

Every sweep point is a run directory under ``<root>/<setting>/<name>`` written through the results store, so
a re-run skips what is complete and redoes what is not. Gridworld configurations of one algorithm run as one
batched program; CartPole runs batch their seeds.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from joblib import Parallel, delayed
from tqdm.auto import tqdm

from reproduction.claims import PAPER_ALGORITHMS, claims_table, final_rows, paper_claims, results_table
from reproduction.figures import cartpole_figure, gridworld_figure, hyperparameter_columns
from reproduction.runs import recipe_defaults
from reproduction.selection import (
    CARTPOLE_RULE,
    GRIDWORLD_RULE,
    Selection,
    SelectionRule,
    markdown_table,
    select,
)
from torchrl_cmdp.io.files import atomic_write
from torchrl_cmdp.io.store import RunStore
from torchrl_cmdp.io.tables import Table

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Recipe:
    """A recipe the report runs: its ``experiment(cfg, run_dir)`` (``recipes/<name>.py``) and the defaults of its
    configuration (its YAML's top level, :func:`~reproduction.runs.recipe_defaults`), which every planned
    configuration starts from (one source for every default)."""

    experiment: Callable[[Mapping[str, Any], Path], Any]
    defaults: Mapping[str, Any]

    def config(self, **values: Any) -> dict[str, Any]:
        """The recipe's defaults with ``values``."""
        return {**self.defaults, **values}


@dataclass(frozen=True)
class PlannedRun:
    """One run directory of the report: which experiment, where, with which configuration."""

    experiment: Callable[[Mapping[str, Any], Path], Any]
    directory: Path
    cfg: dict[str, Any]
    cost: float  # relative expected wall time: the longest runs start first

    def execute(self, threads: int, workers: int | None = None) -> str | None:
        """Run (or resume) it with ``threads`` torch threads and ``workers`` TD threads (``None``: one per core);
        the error as one line if it fails."""
        torch.set_num_threads(threads)
        try:
            self.experiment({**self.cfg, "workers": workers}, self.directory)
        except Exception as err:  # a failed run must not stop the others (docs/conventions.md §sweeps)
            log.exception("%s failed", self.directory)
            return f"{self.directory}: {type(err).__name__}: {err}"
        return None

    def read(self) -> Table:
        return RunStore(self.directory).read(self.cfg)  # checked against complete.json's hash


CARTPOLE_SECONDS = {"smdpo": 2e-3, "gda": 3e-3, "cbp": 7e-3}  # per iteration × trajectory × seed, measured
ABLATION_GRID = {"inner_steps": [1, 10, 100], "eta": [0.1, 1.0, 10.0]}  # the paper's Figure 4


def _gridworld_cfg(
    recipe: Recipe, algorithm: str, gamma: float, scale: Mapping[str, Any], **extra: Any
) -> dict[str, Any]:
    return recipe.config(**{
        "algorithm": {"name": algorithm},
        "env": {"gamma": gamma, "threshold": None, "extra_constraints": False},
        "seeds": list(scale["seeds"]),
        "progress": False,
        "figure": False,
        **extra,
    })  # fmt: skip


def _estimator(name: str) -> dict[str, Any]:
    """The gridworld recipe's ``estimator=<name>`` group (``recipes/config/gridworld/estimator/<name>.yaml``, the one
    source of its settings)."""
    return recipe_defaults(
        Path(__file__).resolve().parents[1] / "recipes" / "config" / "gridworld" / "estimator" / f"{name}.yaml"
    )


def plan_runs(scale: Mapping[str, Any], root: str | Path, recipes: Mapping[str, Recipe]) -> dict[str, list[PlannedRun]]:
    """Every run of the report at ``scale``, by part: ``model_based``, ``ablation``, ``model_free``, ``cartpole``;
    ``recipes``: the ``gridworld`` and ``cartpole`` recipes."""
    root, seeds = Path(root), len(scale["seeds"])
    gridworld, cartpole = recipes["gridworld"], recipes["cartpole"]
    mb, mf, cp = scale["model_based"], scale["model_free"], scale["cartpole"]
    plan: dict[str, list[PlannedRun]] = {"model_based": [], "ablation": [], "model_free": [], "cartpole": []}
    for algorithm in PAPER_ALGORITHMS:
        for gamma in mb["gammas"]:
            cfg = _gridworld_cfg(
                gridworld, algorithm, gamma, scale, iterations=mb["iterations"], log_every=mb["log_every"],
                grid=dict(mb["grids"][algorithm]), estimator=_estimator("exact"),
            )  # fmt: skip
            run = PlannedRun(
                gridworld.experiment, root / "gridworld_model_based" / f"{algorithm}_gamma{gamma}", cfg, 0.0
            )
            plan["model_based"].append(run)
        for n in mf["n_samples"]:
            cfg = _gridworld_cfg(
                gridworld, algorithm, 0.9, scale, iterations=mf["iterations"], log_every=mf["log_every"],
                grid=dict(mf["grids"][algorithm]), n_samples=n, estimator=_estimator("td"),
            )  # fmt: skip
            cost = 2.7e-6 * n * mf["iterations"] * seeds * _grid_size(mf["grids"][algorithm])  # ≈ seconds
            plan["model_free"].append(
                PlannedRun(gridworld.experiment, root / "gridworld_model_free" / f"{algorithm}_n{n}", cfg, cost)
            )
        for i, hp in enumerate(cp["configs"][algorithm]):
            cfg = cartpole.config(
                algorithm={"name": algorithm, **hp},
                seeds=list(scale["seeds"]),
                iterations=cp["iterations"],
                trajectories=cp["trajectories"],
                progress=False,
                figure=False,
            )
            cost = CARTPOLE_SECONDS[algorithm] * cp["iterations"] * cp["trajectories"] * seeds
            plan["cartpole"].append(PlannedRun(cartpole.experiment, root / "cartpole" / f"{algorithm}_{i}", cfg, cost))
    cfg = _gridworld_cfg(
        gridworld, "smdpo", 0.9, scale, iterations=mb["iterations"], log_every=mb["log_every"], grid=ABLATION_GRID,
        estimator=_estimator("exact"),
    )  # fmt: skip
    plan["ablation"].append(
        PlannedRun(gridworld.experiment, root / "gridworld_model_based" / "smdpo_ablation", cfg, 0.0)
    )
    return plan


def _grid_size(grid: Mapping[str, Sequence]) -> int:
    return int(np.prod([len(v) for v in grid.values()])) if grid else 1


class ReportRunsFailed(RuntimeError):
    """Some runs of the report failed; the others are complete in the store (a re-run redoes only these)."""


def run_pending(runs: Sequence[PlannedRun], jobs: int, threads: int, progress: bool = True) -> int:
    """Run every run that is not complete in the store, ``jobs`` at a time in worker processes (joblib's loky
    backend, as Hydra's joblib launcher), longest first; returns how many ran.

    Each job uses one torch thread and one TD thread when ``jobs > 1`` (docs/conventions.md §threads),
    ``threads`` torch threads and a TD thread per core otherwise.
    A failing run is logged and named at the end (:class:`ReportRunsFailed`); the others complete.
    """
    pending = sorted((r for r in runs if not RunStore(r.directory).is_complete(r.cfg)), key=lambda r: -r.cost)
    if not pending:
        return 0
    jobs = max(1, min(jobs, len(pending)))
    per_job, workers = (1, 1) if jobs > 1 else (threads, None)
    log.info("running %d of %d report runs, %d at a time", len(pending), len(runs), jobs)
    if jobs == 1:
        results = (run.execute(per_job, workers) for run in pending)
    else:
        parallel = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")
        results = parallel(delayed(run.execute)(per_job, workers) for run in pending)
    errors = [e for e in tqdm(results, total=len(pending), desc="report runs", disable=not progress) if e]
    if errors:
        raise ReportRunsFailed(f"{len(errors)} of {len(pending)} report runs failed:\n" + "\n".join(errors))
    return len(pending)


def _chosen_rows(table: Table, selections: list[Selection], rule: SelectionRule) -> tuple[Table, list[str]]:
    """The rows of each algorithm's selected configuration, for the figures.

    An algorithm with no feasible configuration is shown with its best configuration ignoring the constraints;
    the returned list names those algorithms.
    """
    unconstrained = {s.algorithm: s for s in select(table, replace(rule, bounds={}))}
    fallback = [s.algorithm for s in selections if s.config is None]
    selections = [unconstrained[s.algorithm] if s.config is None else s for s in selections]
    keep = np.zeros(len(table), dtype=bool)
    for s in selections:
        if s.config is None:
            continue
        mask = table["algorithm"].astype(str) == s.algorithm
        for key, value in s.config.items():
            mask &= np.asarray([str(v) == value for v in table[key]])
        keep |= mask
    return table.where(keep), fallback


def _chosen_rows_all_gammas(table: Table, chosen: Table, facet: str = "gamma") -> Table:
    """Every ``facet`` value's rows of the configurations chosen at one value (selection at γ = 0.9 / largest n)."""
    hp = [c for c in hyperparameter_columns(table) if c != facet]
    picked = {(str(a), *(str(chosen[c][i]) for c in hp)) for i, a in enumerate(chosen["algorithm"])}
    keys = [(str(a), *(str(table[c][i]) for c in hp)) for i, a in enumerate(table["algorithm"])]
    return table.where(np.asarray([k in picked for k in keys]))


def _fallback_note(fallback: list[str]) -> list[str]:
    if not fallback:
        return []
    return [
        f"No feasible configuration for {', '.join(fallback)}: the figure shows its best configuration "
        "ignoring the constraints.",
        "",
    ]


DEVIATIONS = {
    "model_based": "Where ours differ from the paper: the reference code's loops are reproduced to 1e-10 (tests), "
    "but OG uses HiGHS's exact LP optimum where the reference code rounded π* and J* (docs/reference.md §2).",
    "model_free": "Where ours differ from the paper: the TD samples are seeded per seed (the reference code's are "
    "not), so runs match it in distribution, not draw for draw; the updates are applied in blocks of 2|S||A| "
    "(`estimator.block_size=1` is the reference loop; same mean within 0.05 sd, spread within 2%).",
    "cartpole": "Where ours differ from the paper: sMDPO starts from θ₀ ~ N(0, 1) as the reference code does; "
    "with it some seeds keep violating the angle constraint with λ at its cap (README, CartPole; "
    "`algorithm.init_std=0` starts from the uniform policy). The tile coder hashes per tiling block instead of "
    "tiles3's index table, and every seed has its own start and action streams.",
}


def build_report(
    scale: Mapping[str, Any], root: str | Path, out_dir: str | Path, recipes: Mapping[str, Recipe], jobs: int = 1,
    threads: int = 1, progress: bool = True,
) -> Path:  # fmt: skip
    """Run the runs of ``scale`` under ``root`` that are not complete (``jobs`` at a time) with the ``gridworld``
    and ``cartpole`` ``recipes``, and write ``report.md`` with its tables, figures and the paper's claims into
    ``out_dir``."""
    root, out_dir = Path(root), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plan = plan_runs(scale, root, recipes)
    run_pending([run for runs in plan.values() for run in runs], jobs, threads, progress)
    gw_window, cp_window = int(scale["final_window"]["gridworld"]), int(scale["final_window"]["cartpole"])
    sections = [f"# torchrl_cmdp report (scale: {scale['name']})", ""]

    # ----------------------------------------------------------------- model-based gridworld (Table 1, Fig. 1, 4)
    mb = scale["model_based"]
    table = Table.concat(run.read() for run in plan["model_based"])
    at_first_gamma = table.where(table["gamma"] == mb["gammas"][0])
    chosen = select(at_first_gamma, GRIDWORLD_RULE)
    sections += [markdown_table(chosen, GRIDWORLD_RULE, f"Model-based gridworld (Table 1), γ = {mb['gammas'][0]}"), ""]
    selected, fallback = _chosen_rows(at_first_gamma, chosen, GRIDWORLD_RULE)
    model_based = _chosen_rows_all_gammas(table, selected)
    sections += _fallback_note(fallback)
    sections += [
        results_table(
            model_based,
            ["og", "cv"],
            GRIDWORLD_RULE.bounds,
            "gamma",
            gw_window,
            "The selected configurations at every γ",
        ),
        "",
    ]
    for pair in ([0.9, 0.8], [0.8, 0.7]):
        rows = model_based.where(np.isin(model_based["gamma"], pair))
        if len(rows):
            name = f"figure1_gamma_{pair[0]}_{pair[1]}.png"
            gridworld_figure([rows], out_dir / name, sample_every=mb["sample_every"])
            sections += [f"![Figure 1, γ = {pair[0]} / {pair[1]}]({name})", ""]
    sections += [
        "The paper's Figure 1 is captioned γ = 0.9 / 0.8, but its curves match runs at γ = 0.8 / 0.7 "
        "(docs/reference.md §6): both pairs are shown, with the configuration selected at the first γ.",
        "",
        DEVIATIONS["model_based"],
        "",
    ]
    ablation = plan["ablation"][0].read()
    gridworld_figure([ablation], out_dir / "figure4_ablation.png", sample_every=mb["sample_every"])
    sections += [
        "### Ablation (Figure 4): sMDPO's m and η, model-based gridworld",
        "",
        "![Figure 4](figure4_ablation.png)",
        "",
    ]

    # ----------------------------------------------------------------- model-free gridworld (Table 2, Fig. 2)
    mf = scale["model_free"]
    table = Table.concat(run.read() for run in plan["model_free"])
    top = table.where(table["n_samples"] == max(mf["n_samples"]))
    chosen = select(top, GRIDWORLD_RULE)
    sections += [
        markdown_table(chosen, GRIDWORLD_RULE, f"Model-free gridworld (Table 2), n = {max(mf['n_samples'])}"),
        "",
    ]
    rows, fallback = _chosen_rows(top, chosen, GRIDWORLD_RULE)
    model_free = _chosen_rows_all_gammas(table, rows, facet="n_samples")
    sections += _fallback_note(fallback)
    sections += [
        results_table(
            model_free,
            ["og", "cv"],
            GRIDWORLD_RULE.bounds,
            "n_samples",
            gw_window,
            "The selected configurations at every n",
        ),
        "",
    ]
    gridworld_figure([model_free], out_dir / "figure2.png", sample_every=mf["sample_every"], facet="n_samples")
    sections += ["![Figure 2](figure2.png)", "", DEVIATIONS["model_free"], ""]

    # ----------------------------------------------------------------- CartPole (Table 3, Fig. 3)
    table = Table.concat(run.read() for run in plan["cartpole"])
    chosen = select(table, CARTPOLE_RULE)
    sections += [markdown_table(chosen, CARTPOLE_RULE, "CartPole with two constraints (Table 3)"), ""]
    cartpole, fallback = _chosen_rows(table, chosen, CARTPOLE_RULE)
    sections += _fallback_note(fallback)
    sections += [
        results_table(
            cartpole, ["return", "cv_0", "cv_1"], CARTPOLE_RULE.bounds, None, cp_window, "The selected configurations"
        ),
        "",
    ]
    cartpole_figure([cartpole], out_dir / "figure3.png")
    sections += ["![Figure 3](figure3.png)", "", DEVIATIONS["cartpole"], ""]

    # ----------------------------------------------------------------- the paper's claims (§5), the tidy finals
    claims = paper_claims(model_based, model_free, cartpole, ablation, cp_window)
    sections += ["## The paper's result claims", "", claims_table(claims)]
    finals = [
        final_rows(model_based, "model_based", ["og", "cv"], "gamma", gw_window),
        final_rows(model_free, "model_free", ["og", "cv"], "n_samples", gw_window),
        final_rows(cartpole, "cartpole", ["return", "cv_0", "cv_1"], None, cp_window),
    ]
    Table.concat(finals).write_csv(out_dir / "results.csv")
    sections += ["The final values per seed behind the tables: `results.csv`.", ""]
    path = out_dir / "report.md"
    text = "\n".join(sections)
    atomic_write(path, lambda f: f.write(text))
    log.info("wrote %s", path)
    return path
