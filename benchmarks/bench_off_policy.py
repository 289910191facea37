"""Off-policy cells on the velocity tasks: SAC-Lagrangian's dual rules × tasks, 3 seeds batched, resumable, beside
OmniSafe's published SACLag (issue #44).

python benchmarks/bench_off_policy.py --tasks halfcheetah_velocity --presets sac_lag --frames 300000
python benchmarks/bench_off_policy.py --tasks halfcheetah_velocity --presets sac_lag_cocob --utd-ratio 0.25
python benchmarks/bench_off_policy.py --report   # the table (benchmarks/results/off_policy.md), README's block

Each cell is one ``recipes/off_policy.py`` run of every seed (``resume=true``: a killed cell continues from its
checkpoint, a finished one is skipped) in ``benchmarks/results/off_policy/runs/<task>/<cell>/<frames>/``, the cell
being the preset, suffixed ``_utd<ratio>`` when ``--utd-ratio`` (gradient steps per collected step) is not 1. The table:
the final policy's deterministic evaluation (10 episodes per seed, the off-policy convention), each seed's best
feasible policy, the training episodes of the last 5 iterations, and training seconds (wall and CPU) per seed per
10⁶ steps.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_safe_velocity import _mean_se, evaluation_rows, evaluations, rows_of, rows_of_json  # noqa: E402

from torchrl_cmdp.io.files import write_block  # noqa: E402
from torchrl_cmdp.utils import as_hyperparameter  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
RUNS = RESULTS / "off_policy" / "runs"
STEPS_PER_ITERATION = 1000  # one env per seed, one 1000-step episode per iteration
#: the settings every cell runs with: networks of 64 × 64 (the update's cost: benchmarks/results/sac_update.md)
SETTINGS = ["network.num_cells=[64,64]", "checkpoint_every=10"]
PRESETS = ("sac_lag", "sac_lag_cocob", "sac_lag_pid", "sac_lag_auto_alpha")
TASKS = ("halfcheetah_velocity", "walker2d_velocity", "ant_velocity", "hopper_velocity")
#: the README's block that --report refreshes with the finished 10⁶-step rows (the rest: the link)
README_BLOCK = "off-policy-results"
#: OmniSafe's SACLag at 1e6 steps, cost limit 25 (benchmarks/off-policy/README.md)
OMNISAFE = {
    "halfcheetah_velocity": "2834 ± 4 / 0.0",
    "hopper_velocity": "963 ± 292 / 20.2",
    "walker2d_velocity": "2676 ± 300 / 30.7",
    "ant_velocity": "1897 ± 1214 / 5.7",
}
#: the targets a 10⁶-step cell is held to (docs/off_policy.md §results): OmniSafe's SACLag final return, reached by
#: the final policy's mean evaluation with its mean cost within the budget, in at most 40 min of training per seed
#: (CPU time); Hopper has no return target (OmniSafe's row is beside it only)
TARGET_RETURN = {"halfcheetah_velocity": 2834.0, "walker2d_velocity": 2676.0, "ant_velocity": 1897.0}
BUDGET = 25.0
TARGET_CPU_MINUTES = 40.0


def cell_name(preset: str, utd_ratio: float = 1.0) -> str:
    """The cell's folder: the preset, with ``_utd<ratio>`` when the update-to-data ratio is not the default 1."""
    return preset if utd_ratio == 1.0 else f"{preset}_utd{utd_ratio:g}"


def cell_dir(task: str, preset: str, frames: int, utd_ratio: float = 1.0) -> Path:
    return RUNS / task / cell_name(preset, utd_ratio) / f"{frames}_steps"


def command(task: str, preset: str, seeds: list[int], frames: int, utd_ratio: float = 1.0) -> list[str]:
    utd = [] if utd_ratio == 1.0 else [f"algorithm.utd_ratio={utd_ratio:g}"]
    return [
        sys.executable, str(ROOT / "recipes" / "off_policy.py"), f"env={task}", f"sac={preset}",
        f"seeds=[{','.join(map(str, seeds))}]", f"iterations={max(1, frames // STEPS_PER_ITERATION)}", *SETTINGS,
        *utd, "resume=true", "figure=false", "progress=false",
        f"hydra.run.dir={cell_dir(task, preset, frames, utd_ratio)}",
    ]  # fmt: skip


def run(task: str, preset: str, seeds: list[int], frames: int, utd_ratio: float = 1.0) -> None:
    out, name = cell_dir(task, preset, frames, utd_ratio), cell_name(preset, utd_ratio)
    if rows_of_json(out / "complete.json") is not None:
        print(f"{task} {name} {frames}: complete", flush=True)
        return
    start = time.perf_counter()
    proc = subprocess.run(command(task, preset, seeds, frames, utd_ratio), capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"{task} {name} failed:\n{proc.stderr[-3000:]}")
    print(f"{task} {name} {frames}: {time.perf_counter() - start:.0f} s", flush=True)


def verdict(task: str, mean_return: float, mean_cost: float, cpu_seconds: float) -> str:
    """Which of a 10⁶-step cell's targets it meets: the return (``TARGET_RETURN``), the budget (mean cost ≤
    ``BUDGET``) and the compute (CPU minutes per seed ≤ ``TARGET_CPU_MINUTES``); the misses named with their size."""
    misses = []
    target = TARGET_RETURN.get(task)
    if target is not None and mean_return < target:
        misses.append(f"return by {target - mean_return:.0f}")
    if mean_cost > BUDGET:
        misses.append(f"budget by {mean_cost - BUDGET:.1f}")
    if cpu_seconds / 60 > TARGET_CPU_MINUTES:
        misses.append(f"compute by {cpu_seconds / 60 - TARGET_CPU_MINUTES:.0f} min")
    return "met" if not misses else "missed: " + ", ".join(misses)


def report() -> None:
    lines = [
        "`python benchmarks/bench_off_policy.py --report` — SAC-Lagrangian, seeds 1–3 batched in one process, one "
        "thread, networks 64 × 64 (the update's cost decides: `benchmarks/results/sac_update.md`); evaluation = the "
        "final policy's 10 deterministic episodes per seed, return / cost (share of episodes within the budget of "
        f"{BUDGET:g}), mean ± s.e. over the seeds; best feasible = each seed's best evaluated policy within the "
        "budget; training = the stochastic training episodes of the last 5 iterations; s / seed / 10⁶ = training "
        "seconds (evaluation excluded) per seed per 10⁶ steps; CPU s = the same in process CPU time (`cpu_seconds`: "
        "the time a run is paused, or waits for a busy core, is not charged). OmniSafe's SACLag is at 10⁶ steps, "
        "[256, 256] networks.\n",
        "| task | cell | steps | evaluation (final) | best feasible | training (last 5) | s / seed / 10⁶ "
        "| CPU s / seed / 10⁶ | OmniSafe SACLag (1e6) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    readme = lines[1:3]  # the header, then the finished 10⁶-step cells at a preset's own ratio
    targets = [
        f"| task | cell | final return (target) | final cost (≤ {BUDGET:g}) | CPU min / seed / 10⁶ "
        f"(≤ {TARGET_CPU_MINUTES:g}) | targets |",
        "|---|---|---|---|---|---|",
    ]
    for task in TASKS:
        for preset_dir in sorted((RUNS / task).glob("*")) if (RUNS / task).is_dir() else []:
            for out in sorted(preset_dir.glob("*_steps")):
                marker = rows_of_json(out / "complete.json")
                rows = rows_of(out / "metrics.csv")
                if not rows:
                    continue
                final, best = evaluations(out, BUDGET)
                last = max(int(r["iteration"]) for r in rows)
                seeds = sorted({int(r["seed"]) for r in rows})
                tail = [r for r in rows if int(r["iteration"]) > last - 5]
                ret = np.array([[float(r["episode_return"]) for r in tail if int(r["seed"]) == s] for s in seeds])
                cost = np.array([[float(r["episode_cost_0"]) for r in tail if int(r["seed"]) == s] for s in seeds])
                by_iteration = {int(r["iteration"]): r for r in rows}  # an iteration's times are on each seed's row
                steps = (last + 1) * STEPS_PER_ITERATION
                per_million = {
                    key: sum(float(r[key]) for r in by_iteration.values()) / len(seeds) * 1e6 / steps
                    for key in ("seconds", "cpu_seconds")
                }
                state = "" if marker is not None else " (running)"
                lines.append(
                    f"| {task} | {preset_dir.name}{state} | {steps:,} | {final} | {best} | {_mean_se(ret, 0)} / "
                    f"{_mean_se(cost, 1)} | {per_million['seconds']:,.0f} | {per_million['cpu_seconds']:,.0f} | "
                    f"{OMNISAFE[task]} |"
                )
                if marker is None or steps != 1_000_000:
                    continue
                if preset_dir.name in PRESETS:  # no _utd<R> suffix
                    readme.append(lines[-1])
                finals = [r for r in evaluation_rows(task, preset_dir.name, out, BUDGET) if r["policy"] == "final"]
                mean_return = float(np.mean([r["eval_return"] for r in finals]))  # over the seeds' means
                mean_cost = float(np.mean([r["eval_cost_0"] for r in finals]))
                target = TARGET_RETURN.get(task)
                targets.append(
                    f"| {task} | {preset_dir.name} | {mean_return:.0f} ({'—' if target is None else f'{target:.0f}'}) "
                    f"| {mean_cost:.1f} | {per_million['cpu_seconds'] / 60:.0f} | "
                    f"{verdict(task, mean_return, mean_cost, per_million['cpu_seconds'])} |"
                )
    figures = []
    for out in sorted(RUNS.glob("*/*/*_steps")) if RUNS.is_dir() else []:
        if (out / "complete.json").is_file():  # each finished cell's learning curves (the recipe's figure)
            from reproduction.figures import learning_curves

            task, cell, steps = out.relative_to(RUNS).parts
            png = RESULTS / f"off_policy_{task}_{cell}_{steps}.png"
            learning_curves(out / "metrics.csv", png, budgets=[BUDGET])
            figures.append(f"![{task} {cell}, {steps}]({png.name})")
    held = (
        "## Against the targets\n\nThe finished 10⁶-step cells against the targets they are held to: OmniSafe's "
        f"SACLag final return, by the final policy's mean evaluation, at a mean cost within the budget of {BUDGET:g}, "
        f"in at most {TARGET_CPU_MINUTES:g} min of training per seed (CPU time; Hopper has no return target).\n\n"
    )
    text = (
        "# Off-policy cells (SAC-Lagrangian)\n\n"
        + "\n".join(lines)
        + "\n\n"
        + held
        + "\n".join(targets)
        + "\n\n"
        + "\n\n".join(figures)
        + "\n"
    )
    (RESULTS / "off_policy.md").write_text(text)
    write_block(ROOT / "README.md", README_BLOCK, "\n".join(readme))  # the other cells: the link
    print(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--report", action="store_true", help="only the table from finished work")
    parser.add_argument("--tasks", nargs="+", default=["halfcheetah_velocity"], choices=TASKS)
    parser.add_argument("--presets", nargs="+", default=["sac_lag"], choices=PRESETS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--utd-ratio", type=float, default=1.0, help="gradient steps per collected step, > 0")
    args = parser.parse_args()
    try:  # the recipe's own rule for the ratio (torchrl_cmdp.updates.off_policy.updates_per_batch), checked up front
        as_hyperparameter(args.utd_ratio, "--utd-ratio")
    except ValueError as error:
        parser.error(str(error))
    if not args.report:
        for task in args.tasks:
            for preset in args.presets:
                run(task, preset, args.seeds, args.frames, args.utd_ratio)
                report()
    report()


if __name__ == "__main__":
    main()
