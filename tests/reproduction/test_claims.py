"""The report's per-setting tables and claims on hand-made results with known answers; the tables scale's plan."""

import numpy as np
import pytest
import report
from hydra import compose, initialize_config_dir

from reproduction.claims import (
    final_per_seed,
    first_at_level,
    paper_claims,
    results_table,
    settled_iteration,
)
from reproduction.report import PlannedRun, ReportRunsFailed, plan_runs, run_pending
from tests.conftest import ROOT
from torchrl_cmdp.io.store import RunStore
from torchrl_cmdp.io.tables import Table


def _curves(algorithm: str, og: dict[int, list[float]], cv: float = -0.1, **columns) -> Table:
    """Rows for 2 seeds: ``og[iteration] = [seed-1 value, seed-2 value]``."""
    rows = [(it, seed, v) for it, values in og.items() for seed, v in zip((1, 2), values, strict=True)]
    n = len(rows)
    return Table(
        {
            "algorithm": [algorithm] * n,
            "seed": [r[1] for r in rows],
            "iteration": [r[0] for r in rows],
            "og": [r[2] for r in rows],
            "cv": [cv] * n,
            **{k: [v] * n for k, v in columns.items()},
        }
    )


def test_settled_iteration_is_where_the_curve_stays_in_its_band():
    # seed mean 1.0, 0.5, 0.2, 0.06, 0.04, 0.05; band 0.05·1.0 around 0.05: left for good after iteration 20
    table = _curves("smdpo", {0: [1, 1], 10: [0.4, 0.6], 20: [0.2, 0.2], 30: [0.06, 0.06], 40: [0.04, 0.04],
                              50: [0.05, 0.05]})  # fmt: skip
    assert settled_iteration(table) == 30
    assert settled_iteration(_curves("gda", {0: [1, 1], 10: [1, 1]})) == 0
    assert final_per_seed(table, "og", window=2).tolist() == [0.045, 0.045]


def test_first_at_level_needs_the_return_and_every_cv():
    table = Table(
        {
            "seed": [1, 2] * 3,
            "iteration": [0, 0, 1, 1, 2, 2],
            "return": [80, 80, 90, 60, 76, 76],
            "cv_0": [1, -3, -1, -1, -1, -1],  # iteration 0: mean −1 ≤ 0 but return 80 with cv_1 > 0
            "cv_1": [0, 1, -1, -1, 0, 0],
        }
    )
    assert first_at_level(table) == 1  # iteration 0: cv_1's mean is +0.5; iteration 1: return 75, CVs −1
    table = table.where(table["iteration"] != 1)
    assert first_at_level(table) == 2
    assert first_at_level(table, level=100.0) is None


def test_results_table_holds_means_intervals_and_seeds_in_bounds():
    table = _curves("cbp", {0: [1, 1], 5: [0.2, 0.4]}, cv=-0.1, gamma=0.9)
    table = Table.concat([table, _curves("cbp", {0: [1, 1], 5: [0.3, 0.3]}, cv=0.5, gamma=0.8)])
    text = results_table(table, ["og", "cv"], {"cv": (-0.25, 0.0)}, facet="gamma")
    # γ = 0.9: og mean 0.3, CI half-width t(0.975, 1)·sd/√2 = 12.706·0.1414/1.414 = 1.27; 2 of 2 seeds in bounds
    assert "| cbp | 0.9 | 0.3 ± 1.3 | -0.1 ± 0 | 2 / 2 |" in text
    assert "| cbp | 0.8 | 0.3 ± 0 | 0.5 ± 0 | 0 / 2 |" in text


def _tabular(facet: str, values: list, settle: dict[str, int], final: dict[str, float], cv: float) -> Table:
    tables = []
    for algorithm in ("smdpo", "gda", "cbp"):
        for value in values:
            og = {it: [1.0, 1.0] if it < settle[algorithm] else [final[algorithm]] * 2 for it in range(0, 100, 10)}
            tables.append(_curves(algorithm, og, cv=cv, **{facet: value}))
    return Table.concat(tables)


def _cartpole(first: dict[str, int], final_return: dict[str, float], final_cv: float) -> Table:
    rows = {"algorithm": [], "seed": [], "iteration": [], "return": [], "cv_0": [], "cv_1": []}
    for algorithm in ("smdpo", "gda", "cbp"):
        for it in range(30):
            for seed in (1, 2):
                at = it >= first[algorithm]
                rows["algorithm"].append(algorithm)
                rows["seed"].append(seed)
                rows["iteration"].append(it)
                rows["return"].append(final_return[algorithm] if at else 20.0)
                rows["cv_0"].append(final_cv if at else 50.0)
                rows["cv_1"].append(final_cv if at else 50.0)
    return Table(rows)


def _ablation(finals: dict[tuple[float, int], float]) -> Table:
    tables = [_curves("smdpo", {0: [1, 1], 10: [og, og]}, eta=eta, inner_steps=m) for (eta, m), og in finals.items()]
    return Table.concat(tables)


def test_the_paper_claims_come_out_as_the_results_say():
    # what the paper says: sMDPO settles last, same final OG, constraints met; CartPole sMDPO first;
    # more inner steps better
    says = dict(settle={"smdpo": 60, "gda": 20, "cbp": 30}, final={"smdpo": 0.02, "gda": 0.01, "cbp": 0.03})
    model_based = _tabular("gamma", [0.9, 0.8], cv=-0.1, **says)
    model_free = _tabular("n_samples", [1000, 3000], cv=-0.1, **says)
    cartpole = _cartpole({"smdpo": 5, "gda": 6, "cbp": 8}, {"smdpo": 85, "gda": 86, "cbp": 84}, -1.0)
    ablation = _ablation({(0.1, 1): 0.5, (0.1, 10): 0.3, (1.0, 1): 0.4, (1.0, 10): 0.1})
    claims = paper_claims(model_based, model_free, cartpole, ablation, cartpole_window=20)
    assert len(claims) == 10 and all(c.reproduced for c in claims), [c for c in claims if not c.reproduced]
    assert "first at the level: cbp 8, gda 6, smdpo 5" in claims[8].evidence

    # the opposite of each: sMDPO first and 0.5 OG off, constraints violated, CartPole sMDPO never at the level
    # and 30 below the others, more inner steps worse at η = 1
    differs = dict(settle={"smdpo": 10, "gda": 20, "cbp": 30}, final={"smdpo": 0.5, "gda": 0.01, "cbp": 0.03})
    model_based = _tabular("gamma", [0.9, 0.8], cv=0.2, **differs)
    cartpole = _cartpole({"smdpo": 99, "gda": 6, "cbp": 8}, {"smdpo": 55, "gda": 86, "cbp": 84}, -1.0)
    ablation = _ablation({(0.1, 1): 0.5, (0.1, 10): 0.3, (1.0, 1): 0.1, (1.0, 10): 0.4})
    claims = paper_claims(model_based, model_free, cartpole, ablation, cartpole_window=20)
    verdicts = [c.reproduced for c in claims]
    assert verdicts == [False, False, False, True, True, True, False, False, False, False]
    assert "smdpo never" in claims[8].evidence and "non-increasing for 1 of 2 η" in claims[9].evidence


def test_the_tables_scale_runs_exactly_the_papers_selected_configurations(tmp_path):
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "config" / "report"), version_base=None):
        cfg = compose(config_name="report", overrides=["scale=tables"])
    plan = plan_runs(cfg.scale, tmp_path, report.recipes())
    assert {k: len(v) for k, v in plan.items()} == {"model_based": 9, "ablation": 1, "model_free": 9, "cartpole": 3}
    for run in plan["model_based"] + plan["model_free"]:
        assert run.cfg["grid"] == {} and run.cfg["iterations"] == 1500 and run.cfg["seeds"] == [1, 2, 3, 4, 5]
    assert sorted(r.cfg["env"]["gamma"] for r in plan["model_based"]) == [0.7] * 3 + [0.8] * 3 + [0.9] * 3
    assert sorted(r.cfg["n_samples"] for r in plan["model_free"]) == [1000] * 3 + [2000] * 3 + [3000] * 3
    for run in plan["cartpole"]:
        assert run.cfg["iterations"] == 150 and run.cfg["trajectories"] == 50 and len(run.cfg["algorithm"]) == 1
    assert plan["ablation"][0].cfg["grid"] == {"inner_steps": [1, 10, 100], "eta": [0.1, 1.0, 10.0]}


def _tiny_run(tmp_path, name: str, **extra) -> PlannedRun:
    gridworld = report.recipes()["gridworld"]
    values = {"algorithm": {"name": "cbp"}, "estimator": {"name": "exact"}, "seeds": [1], "iterations": 3}
    cfg = gridworld.config(**{**values, "progress": False, "figure": False, **extra})
    return PlannedRun(gridworld.experiment, tmp_path / name, cfg, cost=0.0)


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_failing_report_run_is_named_and_the_others_complete(tmp_path, jobs):
    good, bad = _tiny_run(tmp_path, "good"), _tiny_run(tmp_path, "bad", iterations=0)
    with pytest.raises(ReportRunsFailed, match=r"1 of 2 report runs failed:\n.*bad.*iterations must be an integer"):
        run_pending([bad, good], jobs=jobs, threads=1, progress=False)
    assert RunStore(good.directory).is_complete(good.cfg)
    assert run_pending([good], jobs=jobs, threads=1, progress=False) == 0  # complete: reused, not rerun
    assert np.array_equal(good.read()["iteration"], [0, 1, 2, 3])
