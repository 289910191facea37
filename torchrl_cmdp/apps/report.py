"""The paper's tables and figures in one report: run (or reuse) the sweeps, select, aggregate, plot.

Every sweep point is a run directory under ``<root>/<setting>/<name>`` written through the results store, so
a re-run skips what is complete and redoes what is not. Gridworld configurations of one algorithm run as one
batched program; CartPole runs batch their seeds.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_cmdp.analysis.figures import cartpole_figure, gridworld_figure, hyperparameter_columns
from torchrl_cmdp.analysis.selection import (
    CARTPOLE_RULE,
    GRIDWORLD_RULE,
    Selection,
    SelectionRule,
    markdown_table,
    select,
)
from torchrl_cmdp.apps.experiments import cartpole_experiment, gridworld_experiment
from torchrl_cmdp.io.store import RunStore
from torchrl_cmdp.io.tables import Table

log = logging.getLogger(__name__)
ALGORITHMS = ("smdpo", "gda", "cbp")


def _gridworld_run(root: Path, name: str, cfg: Mapping[str, Any]) -> Table:
    directory = root / name
    gridworld_experiment(cfg, directory)
    return RunStore(directory).read(cfg)  # checked against complete.json's hash


def _gridworld_cfg(algorithm: str, gamma: float, scale: Mapping[str, Any], **extra: Any) -> dict[str, Any]:
    return {
        "algorithm": {"name": algorithm},
        "env": {"gamma": gamma, "threshold": None, "extra_constraints": False},
        "seeds": list(scale["seeds"]),
        "progress": False,
        "figure": False,
        **extra,
    }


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


def build_report(scale: Mapping[str, Any], root: str | Path, out_dir: str | Path) -> Path:
    """Run the sweeps of ``scale`` under ``root`` and write ``report.md`` with its figures into ``out_dir``."""
    root, out_dir = Path(root), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sections = [f"# torchrl_cmdp report (scale: {scale['name']})", ""]

    # ----------------------------------------------------------------- model-based gridworld (Table 1, Fig. 1, 4)
    mb = scale["model_based"]
    tables = []
    for algorithm in ALGORITHMS:
        for gamma in mb["gammas"]:
            cfg = _gridworld_cfg(
                algorithm,
                gamma,
                scale,
                iterations=mb["iterations"],
                log_every=mb["log_every"],
                grid=dict(mb["grids"][algorithm]),
                estimator={"name": "exact"},
            )
            tables.append(_gridworld_run(root / "gridworld_model_based", f"{algorithm}_gamma{gamma}", cfg))
    table = Table.concat(tables)
    at_first_gamma = table.where(table["gamma"] == mb["gammas"][0])
    chosen = select(at_first_gamma, GRIDWORLD_RULE)
    sections += [markdown_table(chosen, GRIDWORLD_RULE, f"Model-based gridworld (Table 1), γ = {mb['gammas'][0]}"), ""]
    selected, fallback = _chosen_rows(at_first_gamma, chosen, GRIDWORLD_RULE)
    selected = _chosen_rows_all_gammas(table, selected)
    sections += _fallback_note(fallback)
    for pair in ([0.9, 0.8], [0.8, 0.7]):
        rows = selected.where(np.isin(selected["gamma"], pair))
        if len(rows):
            name = f"figure1_gamma_{pair[0]}_{pair[1]}.png"
            gridworld_figure([rows], out_dir / name, sample_every=mb["sample_every"])
            sections += [f"![Figure 1, γ = {pair[0]} / {pair[1]}]({name})", ""]
    sections += [
        "The paper's Figure 1 is captioned γ = 0.9 / 0.8, but its curves match runs at γ = 0.8 / 0.7 "
        "(docs/reference.md §6): "
        "both pairs are shown, with the configuration selected at the first γ.",
        "",
    ]
    ablation_cfg = _gridworld_cfg(
        "smdpo",
        0.9,
        scale,
        iterations=mb["iterations"],
        log_every=mb["log_every"],
        grid={"inner_steps": [1, 10, 100], "eta": [0.1, 1.0, 10.0]},
        estimator={"name": "exact"},
    )
    ablation = _gridworld_run(root / "gridworld_model_based", "smdpo_ablation", ablation_cfg)
    gridworld_figure([ablation], out_dir / "figure4_ablation.png", sample_every=mb["sample_every"])
    sections += [
        "### Ablation (Figure 4): sMDPO's m and η, model-based gridworld",
        "",
        "![Figure 4](figure4_ablation.png)",
        "",
    ]

    # ----------------------------------------------------------------- model-free gridworld (Table 2, Fig. 2)
    mf = scale["model_free"]
    tables = []
    for algorithm in ALGORITHMS:
        for n in mf["n_samples"]:
            cfg = _gridworld_cfg(
                algorithm,
                0.9,
                scale,
                iterations=mf["iterations"],
                log_every=mf["log_every"],
                grid=dict(mf["grids"][algorithm]),
                n_samples=n,
                estimator={"name": "td", "sampler": "generative"},
            )
            tables.append(_gridworld_run(root / "gridworld_model_free", f"{algorithm}_n{n}", cfg))
    table = Table.concat(tables)
    top = table.where(table["n_samples"] == max(mf["n_samples"]))
    chosen = select(top, GRIDWORLD_RULE)
    sections += [
        markdown_table(chosen, GRIDWORLD_RULE, f"Model-free gridworld (Table 2), n = {max(mf['n_samples'])}"),
        "",
    ]
    rows, fallback = _chosen_rows(top, chosen, GRIDWORLD_RULE)
    rows = _chosen_rows_all_gammas(table, rows, facet="n_samples")
    sections += _fallback_note(fallback)
    gridworld_figure([rows], out_dir / "figure2.png", sample_every=mf["sample_every"], facet="n_samples")
    sections += ["![Figure 2](figure2.png)", ""]

    # ----------------------------------------------------------------- CartPole (Table 3, Fig. 3)
    cp = scale["cartpole"]
    tables = []
    for algorithm in ALGORITHMS:
        for i, hp in enumerate(cp["configs"][algorithm]):
            cfg = {
                "algorithm": {"name": algorithm, **hp},
                "seeds": list(scale["seeds"]),
                "iterations": cp["iterations"],
                "trajectories": cp["trajectories"],
                "progress": False,
                "figure": False,
            }
            directory = root / "cartpole" / f"{algorithm}_{i}"
            cartpole_experiment(cfg, directory)
            tables.append(RunStore(directory).read(cfg))
    table = Table.concat(tables)
    chosen = select(table, CARTPOLE_RULE)
    sections += [markdown_table(chosen, CARTPOLE_RULE, "CartPole with two constraints (Table 3)"), ""]
    rows, fallback = _chosen_rows(table, chosen, CARTPOLE_RULE)
    sections += _fallback_note(fallback)
    cartpole_figure([rows], out_dir / "figure3.png")
    sections += ["![Figure 3](figure3.png)", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(sections))
    log.info("wrote %s", path)
    return path
