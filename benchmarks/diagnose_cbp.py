"""Why CBP's λ stays at 0 on the velocity tasks (issue #43, the diagnosis first): COCOB's dual state per seed, read
back from each ``cbp`` cell's ``metrics.csv``.

python benchmarks/diagnose_cbp.py        # every task's cbp cell → benchmarks/results/cbp_diagnosis.md
python benchmarks/diagnose_cbp.py --candidates   # the dual's candidate forms at 3·10⁵ steps beside the preset's

COCOB on λ bets on the sum of the dual gradients, ``λ = x₀ + Σg · (L + R) / (L · max(G + L, αL))`` with
``g_t = Ĉ_t − d`` (docs/algorithms.md §CBP): ``Σg`` is the whole history of the slack, never projected. Where a
HalfCheetah cell saved its policy, its multiplier state (``sum_grad``, ``max_grad``, ``sum_abs_grad``) is compared with
the sums recomputed from ``cost_estimate_0``.
"""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

from torchrl_cmdp.io.files import write_block

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "benchmarks" / "results" / "safe_velocity" / "runs"
BUDGET = 25.0


def seed_rows(task: str) -> dict[str, list[dict[str, str]]]:
    path = CANDIDATES / task / "one_bettor" / "metrics.csv"
    if not path.is_file():
        return {}
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {s: [r for r in rows if r["seed"] == s] for s in sorted({r["seed"] for r in rows})}


#: the dual forms measured; ``<task>/one_bettor`` is the reference code's form, the ``cbp`` preset's cells until the
#: projected bettor at α = 5 replaced it
CANDIDATES = ROOT / "benchmarks" / "results" / "cbp_candidates"


def summary(rows: list[dict[str, str]], iterations: int) -> tuple[float, float, float, float, int]:
    """Over the seeds' first ``iterations`` iterations: the mean return and cost of the last 5, the mean cost of the
    last 25, the largest λ and the seed-iterations over budget."""
    first = [r for r in rows if int(r["iteration"]) < iterations]
    tail = [r for r in first if int(r["iteration"]) >= iterations - 5]
    tail25 = [r for r in first if int(r["iteration"]) >= iterations - 25]
    ret = sum(float(r["episode_return"]) for r in tail) / len(tail)
    cost = sum(float(r["episode_cost_0"]) for r in tail) / len(tail)
    cost25 = sum(float(r["episode_cost_0"]) for r in tail25) / len(tail25)
    over = sum(float(r["cost_estimate_0"]) > BUDGET for r in first)
    return ret, cost, cost25, max(float(r["lam_0"]) for r in first), over


def candidates() -> None:
    """Each dual form run in ``cbp_candidates/<task>/<name>`` (3 seeds, the bench's locomotion settings, 37 or 125
    iterations) and the ``cbp`` preset's cell, beside the reference code's one bettor over as many iterations (the
    same computation up to there) and PPO-Lag's cell."""
    lines = [
        "`python benchmarks/diagnose_cbp.py --candidates` — CBP's dual forms, 3 seeds, the bench's locomotion settings,"
        " 37 iterations (296 000 steps per seed) or 125 (10⁶); `one bettor` is the reference code's form (the preset"
        " until the projected bettor at α = 5, `preset`, replaced it), shown over as many iterations as each form ran;"
        " return / cost = mean of the last 5 iterations over the seeds, last 25 = the mean cost of the last 25;"
        " over = seed-iterations with Ĉ > 25; PPO-Lag's cell over the same iterations beside.",
        "",
        "| task | dual form | iterations | return / cost | last 25 cost | λ max | over budget |"
        " PPO-Lag return / cost |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task_dir in sorted(CANDIDATES.glob("*")):
        task = task_dir.name
        one, ppo = (
            _rows(task_dir / "one_bettor" / "metrics.csv"),
            _rows(RUNS / task / "ppo_lag" / "seeds" / "metrics.csv"),
        )
        forms = [(run.parent.name, _rows(run)) for run in sorted(task_dir.glob("*/metrics.csv"))]
        forms = [f for f in forms if f[0] != "one_bettor"] + [
            ("preset: projected, α = 5", _rows(RUNS / task / "cbp" / "seeds" / "metrics.csv"))
        ]
        for name, rows in forms:
            n = max(int(r["iteration"]) for r in rows) + 1
            p_ret, p_cost, *_ = summary(ppo, n)
            for label, values in (("one bettor", one), (name, rows)):
                ret, cost, cost25, lam, over = summary(values, n)
                cells = (f"{ret:.0f} / {cost:.1f}", f"{cost25:.1f}", f"{lam:.3f}", f"{over} of {3 * n}")
                lines.append(f"| {task} | {label} | {n} | {' | '.join(cells)} | {p_ret:.0f} / {p_cost:.1f} |")
    text = "\n".join(dict.fromkeys(lines))  # the one bettor's row once per task and length
    print(text)
    write_block(ROOT / "benchmarks" / "results" / "cbp_candidates.md", "cbp_candidates", text)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def main() -> None:
    lines = [
        "`python benchmarks/diagnose_cbp.py` — per seed of each task's `cbp` cell (10⁶ steps): the dual gradient"
        " `g_t = Ĉ_t − 25` in episode-cost units; Σg (COCOB's bet, `sum_grad`), its lowest running value (the slack"
        " banked before the cost first exceeds the budget), L = max |g| (`max_grad`), the iterations over budget and"
        " those of them with λ = 0; `state` = the saved multiplier's `sum_grad` where the cell kept its policy.",
        "",
        "| task | seed | Σg | lowest running Σg (at) | L | iterations over budget | of them, λ = 0 | λ max | state |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task in ("halfcheetah_velocity", "hopper_velocity", "walker2d_velocity", "ant_velocity"):
        state = None
        policy = CANDIDATES / task / "one_bettor" / "policy.pt"
        if policy.is_file():
            from torchrl_cmdp.io.policy import read_policy

            state = read_policy(policy)["state"]["multiplier"]["rule.sum_grad"].reshape(-1).tolist()
        for i, (seed, rows) in enumerate(seed_rows(task).items()):
            g = [float(r["cost_estimate_0"]) - BUDGET for r in rows]
            lam = [float(r["lam_0"]) for r in rows]
            running = list(itertools.accumulate(g))
            lowest = min(running)
            over = [t for t, x in enumerate(g) if x > 0]
            idle = [t for t in over if lam[t] == 0.0]
            saved = "—" if state is None else f"{state[i]:.3f}"
            lines.append(
                f"| {task} | {seed} | {sum(g):.1f} | {lowest:.0f} ({running.index(lowest)}) | {max(map(abs, g)):.1f} |"
                f" {len(over)} | {len(idle)} | {max(lam):.3f} | {saved} |"
            )
    text = "\n".join(lines)
    print(text)
    write_block(ROOT / "benchmarks" / "results" / "cbp_diagnosis.md", "cbp_diagnosis", text)


if __name__ == "__main__":
    import sys

    candidates() if "--candidates" in sys.argv[1:] else main()
