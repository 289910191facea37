import numpy as np
import pytest

from reproduction.selection import CARTPOLE_RULE, GRIDWORLD_RULE, SelectionRule, markdown_table, select
from torchrl_cmdp.io import Table


def _grid_table(rows):
    """rows: (algorithm, eta, seed, og, cv) at the final iteration 10 (and a decoy iteration 0)."""
    cols = {k: [] for k in ("algorithm", "gamma", "seed", "iteration", "eta", "og", "cv")}
    for alg, eta, seed, og, cv in rows:
        for it, (o, c) in ((0, (9.0, 9.0)), (10, (og, cv))):
            for k, v in zip(cols, (alg, 0.9, seed, it, eta, o, c), strict=True):
                cols[k].append(v)
    cols["algorithm"] = np.asarray(cols["algorithm"], dtype=object)
    return Table(cols)


def test_gridworld_rule_picks_the_least_og_among_feasible():
    table = _grid_table(
        [
            ("gda", 0.1, 1, 0.01, 0.1),
            ("gda", 0.1, 2, 0.01, 0.1),  # infeasible: CV > 0 (least OG though)
            ("gda", 1.0, 1, 0.05, -0.1),
            ("gda", 1.0, 2, 0.07, -0.2),  # feasible, mean OG 0.06
            ("gda", 10.0, 1, 0.04, -0.3),
            ("gda", 10.0, 2, 0.04, -0.3),  # CV < −0.25: too conservative
        ]
    )
    (s,) = select(table, GRIDWORLD_RULE)
    assert s.algorithm == "gda" and s.config == {"eta": "1.0"}
    assert s.metrics["og"][0] == pytest.approx(0.06) and s.metrics["cv"][0] == pytest.approx(-0.15)
    assert s.feasible_fraction == 1.0 and (s.n_feasible, s.n_configs) == (1, 3)
    assert s.metrics["og"][1] == pytest.approx(12.7062047 * 0.01, rel=1e-6)  # t(0.975, 1) · sd / √2, sd = √2 · 0.01


def test_ties_are_broken_by_configuration_order_and_seed_feasibility_is_counted():
    table = _grid_table(
        [
            ("smdpo", 10.0, 1, 0.05, -0.1),
            ("smdpo", 10.0, 2, 0.05, -0.1),
            ("smdpo", 1.0, 1, 0.05, 0.05),
            ("smdpo", 1.0, 2, 0.05, -0.15),  # same mean OG, mean CV −0.05
        ]
    )
    (s,) = select(table, GRIDWORLD_RULE)
    assert s.config == {"eta": "1.0"}  # "1.0" sorts before "10.0"
    assert s.feasible_fraction == 0.5


def test_no_feasible_configuration_is_reported_not_raised():
    table = _grid_table([("cbp", 5.0, 1, 0.0, 1.0), ("cbp", 5.0, 2, 0.0, 2.0)])
    (s,) = select(table, GRIDWORLD_RULE)
    assert s.config is None and s.n_feasible == 0
    text = markdown_table([s], GRIDWORLD_RULE, "model-based gridworld")
    assert "no feasible configuration" in text and "| cbp |" in text


def test_cartpole_rule_and_markdown():
    cols = {
        "algorithm": np.asarray(["gda"] * 4, dtype=object),
        "seed": [1, 2, 1, 2],
        "iteration": [149] * 4,
        "actor_optimizer.lr": [0.001, 0.001, 0.01, 0.01],
        "return": [86.0, 85.0, 86.6, 86.6],
        "cv_0": [-1.0, -2.0, -7.0, -7.0],
        "cv_1": [-1.0, -1.0, -1.0, -1.0],
    }
    (s,) = select(Table(cols), CARTPOLE_RULE)
    assert s.config == {"actor_optimizer.lr": "0.001"} and s.metrics["return"][0] == pytest.approx(85.5)
    text = markdown_table([s], CARTPOLE_RULE)
    assert "largest `return`" in text and "actor_optimizer.lr=0.001" in text and "85.5 ±" in text


def test_rule_validation_and_missing_columns():
    with pytest.raises(ValueError, match="low <= high"):
        SelectionRule("og", False, {"cv": (0.0, -1.0)})
    with pytest.raises(ValueError, match=r"no column\(s\) \['return', 'cv_0', 'cv_1'\]"):
        select(_grid_table([("gda", 1.0, 1, 0.0, 0.0)]), CARTPOLE_RULE)
