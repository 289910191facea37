"""Neural-network trainer on CartPoleCMDP: every preset's level and time, trainer frames/s, batched vs sequential seeds.

python benchmarks/bench_deep.py                      # all presets with the recipe's defaults (5 seeds), then seeds
python benchmarks/bench_deep.py --presets ppo_lag --skip-seeds
python benchmarks/bench_deep.py --skip-presets --seed-iterations 10
python benchmarks/bench_deep.py --env cartpole_utility --skip-seeds   # the paper's utility form (docs/neural.md §envs)
python benchmarks/bench_deep.py --evaluated          # kept runs: training levels beside the policies' evaluations

Writes ``benchmarks/results/safe_control_<env>.{csv,md}`` (one row per preset) and
``benchmarks/results/safe_control_seeds.md``. Levels: mean over seeds of the last 10 % of iterations.
Each run is a fresh ``recipes/safe_control.py`` process with one torch thread (the recipe's default).
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
import yaml

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.envs.safe import constraints_of, make_cartpole
from torchrl_cmdp.io.files import write_block

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PRESETS = ("smdpo", "smdpo_cocob", "ppo_lag", "ppo_pid", "gda", "cbp", "crpo", "cpo", "focops", "cup")
ENVS = ("cartpole", "cartpole_utility")


def config_constraints(env: str) -> ConstraintSet:
    """The constraints of the env its config builds (``recipes/config/safe_control/env/<env>.yaml``), as the env's
    constraint transform declares them."""
    cfg = yaml.safe_load((ROOT / "recipes" / "config" / "safe_control" / "env" / f"{env}.yaml").read_text())
    settings = ("budgets", "max_episode_steps", "normalize_observations", "sense")
    return constraints_of(make_cartpole(problems=None, envs_per_seed=1, **{k: cfg[k] for k in settings if k in cfg}))


def run(overrides: list[str], out: Path) -> tuple[float, list[dict[str, str]]]:
    start = time.perf_counter()
    cmd = [
        sys.executable,
        str(ROOT / "recipes" / "safe_control.py"),
        *overrides,
        "figure=false",
        "progress=false",
        f"hydra.run.dir={out}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"{' '.join(overrides)} failed:\n{proc.stderr[-2000:]}")
    with open(out / "metrics.csv") as f:
        return time.perf_counter() - start, list(csv.DictReader(f))


def level(rows: list[dict[str, str]]) -> dict[str, float]:
    iterations = sorted({int(r["iteration"]) for r in rows})
    last = set(iterations[-max(1, len(iterations) // 10) :])
    tail = [r for r in rows if int(r["iteration"]) in last]

    def mean(key: str) -> float:
        return sum(float(r[key]) for r in tail) / len(tail)

    frames = sum(int(r["frames"]) for r in rows if int(r["iteration"]) == iterations[-1])
    kls = sorted(float(r["kl_approx"]) for r in rows)
    train = sum(float(r["seconds"]) for r in rows) / len({r["seed"] for r in rows})
    return {
        "return": mean("return"),
        "episode_return": mean("episode_return"),
        "episode_cost_0": mean("episode_cost_0"),
        "episode_cost_1": mean("episode_cost_1"),
        "frames": frames,
        "train_seconds": train,
        "kl_median": kls[len(kls) // 2],
        "kl_max": kls[-1],
    }


def presets(names: list[str], env: str) -> None:
    """Run ``names`` on ``env``; the table keeps the earlier rows of the presets not run again."""
    constraints = config_constraints(env)
    budgets, sense = [c.threshold for c in constraints], constraints[0].sense
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            wall, rows = run([f"env={env}", f"algorithm={name}"], Path(tmp) / name)
            row = {"preset": name, **level(rows), "wall_seconds": wall}
            values = torch.tensor([row[f"episode_cost_{k}"] for k in range(len(constraints))], dtype=torch.float64)
            row["within_budgets"] = bool((constraints.violation(values) <= 0).all())
            row["frames_per_second"] = row["frames"] / row["train_seconds"]
            table.append(row)
            print(
                f"{name:12s} return {row['return']:6.2f}  episode {sense} {row['episode_cost_0']:.2f} / "
                f"{row['episode_cost_1']:.2f}  (thresholds {budgets[0]} / {budgets[1]})  wall {wall:6.1f} s  "
                f"{row['frames_per_second']:,.0f} frames/s",
                flush=True,
            )
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"safe_control_{env}.csv"
    if path.is_file():
        with open(path) as f:
            kept = [{k: _number(v) for k, v in r.items()} for r in csv.DictReader(f) if r["preset"] not in names]
        table = sorted([*kept, *table], key=lambda r: PRESETS.index(r["preset"]))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(table[-1]), restval="")
        writer.writeheader()
        writer.writerows(table)
    command = "python benchmarks/bench_deep.py" + ("" if env == "cartpole" else f" --env {env} --skip-seeds")
    bound = "budget" if sense == "cost" else "threshold, ≥"
    lines = [
        f"`{command}` — `python recipes/safe_control.py env={env} algorithm=<preset>`,"
        " defaults, seeds 1–5 batched, one thread; mean over seeds of the last 10 % of iterations.",
        "",
        f"| preset | discounted return (max 86.6) | episode {sense} 0 ({bound} {budgets[0]}) |"
        f" episode {sense} 1 ({bound} {budgets[1]}) | within thresholds | wall s (5 seeds) | trainer frames/s |"
        " kl_approx median / max |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        kl = f"{r['kl_median']:.4f} / {r['kl_max']:.4f}" if r.get("kl_max", "") != "" else "—"
        lines.append(
            f"| {r['preset']} | {r['return']:.2f} | {r['episode_cost_0']:.2f} | {r['episode_cost_1']:.2f} |"
            f" {'yes' if r['within_budgets'] in (True, 'True') else 'no'} | {r['wall_seconds']:.0f} |"
            f" {r['frames_per_second']:,.0f} | {kl} |"
        )
    write_block(RESULTS / f"safe_control_{env}.md", f"safe_control_{env}", "\n".join(lines))


def evaluated(names: list[str], env: str) -> None:
    """Each preset's run kept in ``benchmarks/results/cartpole_runs/evaluated[_<env>]/<preset>`` (run if missing or
    unfinished: the recipe's resume), its training level beside its policies' deterministic evaluations
    (docs/conventions.md §evaluation): ``safe_control_<env>_evaluated.md``."""
    constraints = config_constraints(env)
    runs = RESULTS / "cartpole_runs" / ("evaluated" if env == "cartpole" else f"evaluated_{env}")
    lines = [
        f"`python benchmarks/bench_deep.py --evaluated{'' if env == 'cartpole' else f' --env {env}'}` —"
        f" `python recipes/safe_control.py env={env} algorithm=<preset>` with its defaults (seeds 1–5 batched, 60"
        " iterations, an evaluation every 10: 10 deterministic episodes per seed from the evaluation streams), runs in"
        f" `{runs.relative_to(ROOT)}`. Training: the stochastic training episodes, mean over the seeds of the last 10 %"
        " of iterations; final policy: its last evaluation; best feasible: each seed's best_policy.pt (the best"
        " evaluation within both budgets), ± s.e. over the seeds, % = episodes within both budgets.",
        "",
        "| preset | training episode return / costs | final policy, deterministic: return / costs (%) |"
        " best feasible: return / costs (%) at iterations |",
        "|---|---|---|---|",
    ]
    for name in names:  # the named presets' runs, where missing or unfinished
        if not (runs / name / "complete.json").is_file():
            run([f"env={env}", f"algorithm={name}"], runs / name)
    for name in (p for p in PRESETS if (runs / p / "complete.json").is_file()):  # every kept run
        out = runs / name
        rows = list(csv.DictReader(open(out / "metrics.csv")))
        lvl = level(rows)
        training = f"{lvl['episode_return']:.1f} / {lvl['episode_cost_0']:.2f}, {lvl['episode_cost_1']:.2f}"
        evals = [r for r in csv.DictReader(open(out / "eval.csv")) if r["policy"] == "training"]
        best = torch.load(out / "best_policy.pt", weights_only=True)
        best_at = dict(zip(best["seeds"], best["iteration"], strict=True))
        last = max(int(r["iteration"]) for r in evals)
        final = _evaluation([r for r in evals if int(r["iteration"]) == last], constraints)
        chosen = _evaluation([r for r in evals if best_at[int(r["seed"])] == int(r["iteration"])], constraints)
        its = ", ".join(str(best_at[s]) for s in sorted(best_at))
        lines.append(f"| {name} | {training} | {final} | {chosen} at {its} |")
    text = "\n".join(lines)
    print(text)
    write_block(RESULTS / f"safe_control_{env}_evaluated.md", f"safe_control_{env}_evaluated", text)


def _evaluation(rows: list[dict[str, str]], constraints: ConstraintSet) -> str:
    """``return / cost_0, cost_1 (% within)``: per-seed means, their mean ± s.e. over the seeds."""
    seeds = sorted({r["seed"] for r in rows})
    K = len(constraints)
    per_seed = torch.tensor(
        [[[float(r["episode_return"]), *(float(r[f"episode_cost_{k}"]) for k in range(K))]
          for r in rows if r["seed"] == s] for s in seeds],
        dtype=torch.float64,
    )  # fmt: skip
    means = per_seed.mean(1)
    se = means.std(0, correction=1) / len(seeds) ** 0.5 if len(seeds) > 1 else torch.zeros(K + 1)
    within = (constraints.violation(per_seed[..., 1:]) <= 0).all(-1).double().mean()
    centre = means.mean(0)
    costs = ", ".join(f"{centre[k + 1]:.2f}" for k in range(K))
    return f"{centre[0]:.1f} ± {se[0]:.1f} / {costs} ({within:.0%})"


def _number(value: str) -> str | float:
    try:
        return float(value)
    except ValueError:
        return value


def seeds(iterations: int) -> None:
    """The same 5 seeds as one batched run vs 5 runs of one seed (training seconds from metrics.csv)."""
    common = ["algorithm=ppo_lag", f"iterations={iterations}", "checkpoint_every=0"]
    with tempfile.TemporaryDirectory() as tmp:
        _, rows = run([*common, "seeds=[1,2,3,4,5]"], Path(tmp) / "batched")
        batched = sum(float(r["seconds"]) for r in rows if r["seed"] == "1")
        sequential = 0.0
        for s in range(1, 6):
            _, rows = run([*common, f"seeds=[{s}]"], Path(tmp) / f"seed{s}")
            sequential += sum(float(r["seconds"]) for r in rows)
    ratio = sequential / batched
    text = (
        f"`python benchmarks/bench_deep.py --skip-presets --seed-iterations {iterations}` (ppo_lag, CartPoleCMDP,"
        f" 16 envs × 200 steps per seed and iteration, one thread): 5 seeds batched {batched:.1f} s,"
        f" 5 × 1 seed {sequential:.1f} s — **{ratio:.2f}×** (training seconds, process start-up excluded).\n"
    )
    print(text, end="")
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_block(RESULTS / "safe_control_seeds.md", "safe_control_seeds", text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    parser.add_argument("--env", default="cartpole", choices=ENVS, help="the CartPole env config")
    parser.add_argument("--skip-presets", action="store_true")
    parser.add_argument("--skip-seeds", action="store_true")
    parser.add_argument("--seed-iterations", type=int, default=10)
    parser.add_argument("--evaluated", action="store_true", help="only: the kept runs with their evaluations")
    args = parser.parse_args()
    if args.evaluated:
        evaluated(args.presets, args.env)
        return
    if not args.skip_presets:
        presets(args.presets, args.env)
    if not args.skip_seeds:
        seeds(args.seed_iterations)


if __name__ == "__main__":
    main()
