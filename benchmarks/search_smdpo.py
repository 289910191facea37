"""sMDPO's hyperparameter search on HalfCheetah velocity, resumable, and its record (docs/neural.md §search).

python benchmarks/search_smdpo.py                 # the search (recipes/config/safe_control/search/smdpo.yaml)
python benchmarks/search_smdpo.py --report        # only the record, from the finished trials

Runs ``recipes/safe_control.py -m +search=smdpo`` (Hydra's Optuna sweeper, TPE with a fixed seed) with its trials
in ``benchmarks/results/smdpo_search/runs/trial_<digest of the overrides>``. Killed and run again, the sweeper
proposes the same trials (the same seed and the same scores) and the recipe skips the finished ones
(``resume=true``), so only the unfinished trial trains again, from its last checkpoint.

Writes ``benchmarks/results/smdpo_search.csv`` (a row per trial: its parameters, score, final return and costs,
per-update ``kl_approx`` median and max, seconds) and ``smdpo_search.md`` (the space, the budget and the trials
ranked by score).
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import subprocess
import sys
from pathlib import Path

import yaml

from torchrl_cmdp.io.files import write_block

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
RUNS = RESULTS / "smdpo_search" / "runs"
SEARCH = ROOT / "recipes" / "config" / "safe_control" / "search" / "smdpo.yaml"
#: the preset before the search (eta 0.3, clip 0.2) with the locomotion benchmark's settings, one seed, the trials'
#: budget (run at commit 7a82f28, before the preset took the search's values):
#: python recipes/safe_control.py env=halfcheetah_velocity algorithm=smdpo seeds=[1] iterations=37
#:   algorithm.minibatch_size=100 algorithm.actor_optimizer.lr=3e-4 algorithm.target_kl=0.02 checkpoint_every=5
#:   resume=true hydra.run.dir=benchmarks/results/smdpo_search/baseline
BASELINE = RESULTS / "smdpo_search" / "baseline"


def search(extra: list[str]) -> None:
    command = [sys.executable, str(ROOT / "recipes" / "safe_control.py"), "-m", "+search=smdpo"]
    proc = subprocess.run([*command, f"hydra.sweep.dir={RUNS}", *extra], capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"the search failed:\n{proc.stderr[-3000:]}")


def trials(directories: list[Path] | None = None) -> list[dict]:
    """The finished trials (default: every ``trial_*`` of the search), best score first."""
    found = []
    for trial in sorted(RUNS.glob("trial_*")) if directories is None else directories:
        complete, metrics = trial / "complete.json", trial / "metrics.csv"
        if not complete.is_file():
            continue
        overrides = yaml.safe_load((trial / ".hydra" / "overrides.yaml").read_text())
        params = dict(o.split("=", 1) for o in overrides if o.startswith("algorithm."))
        with open(metrics) as f:
            rows = list(csv.DictReader(f))
        last = max(int(r["iteration"]) for r in rows)
        tail = [r for r in rows if int(r["iteration"]) > last - 5]
        kl = [float(r["kl_approx"]) for r in rows]
        costs = sorted(k for k in rows[0] if k.startswith("episode_cost_"))
        found.append(
            {
                "trial": trial.name,
                **{k.removeprefix("algorithm."): v for k, v in sorted(params.items())},
                "score": json.loads(complete.read_text())["score"],
                "final_return": statistics.mean(float(r["episode_return"]) for r in tail),
                **{f"final_{k}": statistics.mean(float(r[k]) for r in tail) for k in costs},
                "kl_median": statistics.median(kl),
                "kl_max": max(kl),
                "seconds": sum(float(r["seconds"]) for r in rows),
            }
        )
    return sorted(found, key=lambda t: -t["score"])


def report() -> None:
    found = trials()
    baseline = trials([BASELINE])  # the committed preset with the locomotion settings, the same budget
    space = yaml.safe_load(SEARCH.read_text())
    sweeper = space["hydra"]["sweeper"]
    fields = list(dict.fromkeys(k for t in [*found, *baseline] for k in t))
    with open(RESULTS / "smdpo_search.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows([{**t, "trial": "baseline"} for t in baseline] + found)
    steps = space["iterations"] * 8 * 1000
    lines = [
        f"`python benchmarks/search_smdpo.py` — Optuna TPE (seed {sweeper['sampler']['seed']}, "
        f"{sweeper['sampler']['n_startup_trials']} random trials first) through Hydra's Optuna sweeper, "
        f"{len(found)} of {sweeper['n_trials']} trials finished; each trial sMDPO on HalfCheetah velocity, seed "
        f"{space['seeds'][0]}, {steps:,} steps; score = mean episode return of the last 5 iterations − 10 × the "
        "cost over its budget (`recipes/safe_control.py` `score`).",
        "",
        "Space (`recipes/config/safe_control/search/smdpo.yaml`):",
        "",
        *(f"- `{name}`: `{value}`" for name, value in sweeper["params"].items()),
        "",
    ]
    if baseline:
        lines += [f"Baseline (the preset before the search, η 0.3 and clip 0.2, as the benchmark ran it; the same "
                  f"seed and budget): score "
                  f"{baseline[0]['score']:.1f}, kl median {baseline[0]['kl_median']:.4f}, max "
                  f"{baseline[0]['kl_max']:.4f}.", ""]  # fmt: skip
    if found:
        shown = [k for k in fields if k not in ("trial", "seconds")]
        lines += [
            "| " + " | ".join(shown) + " |",
            "|" + "---|" * len(shown),
            *("| " + " | ".join(_cell(t.get(k, "")) for k in shown) + " |" for t in found),
        ]
    write_block(RESULTS / "smdpo_search.md", "smdpo_search", "\n".join(lines))
    print("\n".join(lines))


def _cell(value: object) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--report", action="store_true", help="only the record of the finished trials")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for the sweep")
    args = parser.parse_args()
    if not args.report:
        search(args.overrides)
    report()


if __name__ == "__main__":
    main()
