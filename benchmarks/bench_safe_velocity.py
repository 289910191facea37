"""Velocity-constrained MuJoCo tasks: presets × seeds × tasks, resumable, beside OmniSafe's published numbers.

python benchmarks/bench_safe_velocity.py --throughput             # raw gymnasium vs the recipe's collection
python benchmarks/bench_safe_velocity.py                          # the plan: 4 tasks x 7 presets, and effort
python benchmarks/bench_safe_velocity.py --tasks hopper_velocity --presets smdpo --seeds 1 --frames 200000
python benchmarks/bench_safe_velocity.py --report                 # tables and figures from what is finished
python benchmarks/bench_safe_velocity.py --batching --iterations 4  # 3 seeds in one process vs 3 processes

Each cell is one run, ``recipes/safe_control.py env=<task> algorithm=<preset> seeds=[1,2,3]`` (the seeds as one
batch, docs/conventions.md §seeds), in ``benchmarks/results/safe_velocity/runs/<task>/<preset>/seeds`` with a
checkpoint every 5 iterations and ``resume=true``: a killed or unfinished benchmark, run again (in a later
sitting too), continues every unfinished run from its last checkpoint and skips the finished ones. The report
reads a cell's ``seeds`` run where it exists, else its ``seed<s>`` runs (one process per seed, made by the code
before the seeds were batched: the same algorithm and settings, other random streams). The locomotion settings below are
passed to every run but a tuned preset's (minibatches of 100, 10 epochs; to the Adam presets OmniSafe's lr 3e-4 and
target KL 0.02); sMDPO runs its preset, tuned on HalfCheetah velocity by ``benchmarks/search_smdpo.py``.

Writes ``benchmarks/results/safe_velocity.csv`` (a row per task, algorithm, seed and evaluation point),
``safe_velocity_eval.csv`` (per cell and seed, the final and the best feasible policy's deterministic evaluation),
``safe_velocity_<task>.png`` (episode return and cost vs env steps, budget dashed, mean ± 95 % CI over seeds)
and ``safe_velocity.md``: the final return / cost in OmniSafe's layout (an algorithm per row, a task per column) beside
OmniSafe's published 1e6 numbers, then every cell's columns (cumulative overshoot, peak cost, seconds, KL). It
rewrites the README's velocity block with the HalfCheetah rows; docs/benchmarks.md reads the table.
"""

from __future__ import annotations

import argparse
import csv
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from torchrl_cmdp.io.files import write_block

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
RUNS = RESULTS / "safe_velocity" / "runs"
ENVS = 8  # the task configs' envs_per_seed
STEPS_PER_ENV = 1000  # the task configs' steps_per_env: one 1000-step episode per env and iteration
STEPS_PER_ITERATION = ENVS * STEPS_PER_ENV
LOCOMOTION = ["algorithm.minibatch_size=100", "checkpoint_every=5"]
#: and, for the presets whose policy step is Adam (gda steps by natural gradient, cbp by coin betting: no lr)
ADAM_LOCOMOTION = ["algorithm.actor_optimizer.lr=3e-4", "algorithm.target_kl=0.02"]
#: and for CBP, COCOB's warm-up on λ: at the preset's α = 50 (CartPole's) the αL term holds λ back for the first ~50
#: iterations of these tasks' large slacks, and the cost runs over (docs/algorithms.md §CBP)
CBP_LOCOMOTION = ["algorithm.dual.alpha=5.0"]
#: presets whose own minibatch size, learning rate and target KL were tuned on these tasks (smdpo: by the search,
#: benchmarks/results/smdpo_search.md): they run with them, not with the locomotion settings above
TUNED = ("smdpo",)
PRESETS = ("ppo_lag", "smdpo", "ppo_pid", "gda", "cbp", "crpo", "cpo", "focops", "cup")
PLAN = [
    ("halfcheetah_velocity", PRESETS),
    ("hopper_velocity", PRESETS),
    ("walker2d_velocity", PRESETS),
    ("ant_velocity", PRESETS),
    ("halfcheetah_velocity_effort", ("smdpo", "ppo_lag")),
]
#: the tasks of the table in OmniSafe's layout (an algorithm per row, a task per column)
TABLE_TASKS = ("halfcheetah_velocity", "hopper_velocity", "walker2d_velocity", "ant_velocity")
#: overrides every cell of a task runs with, each a deviation from OmniSafe's settings: Ant's first policy at
#: σ₀ = 0.25, not OmniSafe's 1, whose ``0.5 ‖a‖²`` charge pays for ending episodes early (docs/benchmarks.md §ant)
TASK_SETTINGS: dict[str, list[str]] = {"ant_velocity": ["network.init_std=0.25"]}
#: cells beside the table's, run and reported as their tasks' last rows: name → (preset, its overrides, tasks)
VARIANTS: dict[str, tuple[str, list[str], tuple[str, ...]]] = {
    # Ant at OmniSafe's first σ of 1 (docs/neural.md §envs), every preset
    **{f"{p}_init_std_1": (p, ["network.init_std=1.0"], ("ant_velocity",)) for p in PRESETS},
    # CPO's linearised episode cost over the steps per env (its form before the mean episode length) and over one
    # step (OmniSafe's): docs/algorithms.md §CPO
    "cpo_steps_horizon": (
        "cpo",
        ["algorithm.actor_optimizer.cost_horizon=steps"],
        ("hopper_velocity", "walker2d_velocity"),
    ),
    "cpo_per_step_horizon": (
        "cpo",
        ["algorithm.actor_optimizer.cost_horizon=per_step"],
        ("halfcheetah_velocity", "walker2d_velocity"),
    ),
    # sMDPO as its preset was before the ≤ 300 s target (minibatches of 200 at the search's lr 1e-3; now 800 at 2e-3,
    # docs/neural.md §speed), and so on Ant at σ₀ = 1 too
    **{
        f"smdpo_minibatch_200_lr_1e-3{suffix}": (
            "smdpo",
            ["algorithm.minibatch_size=200", "algorithm.actor_optimizer.lr=1e-3", *overrides],
            tasks,
        )
        for suffix, overrides, tasks in (
            ("", [], (*TABLE_TASKS, "halfcheetah_velocity_effort")),
            ("_init_std_1", ["network.init_std=1.0"], ("ant_velocity",)),
        )
    },
}


def cells(task: str, presets: tuple[str, ...]) -> tuple[str, ...]:
    """The cells of ``task``: its presets, then its variants."""
    return presets + tuple(name for name, (_, _, tasks) in VARIANTS.items() if task in tasks)


#: OmniSafe's published on-policy numbers (cost limit 25, -v4 tasks), return / cost at 1e6 and 1e7 steps (≈: read
#: off its 1e6 curves), and its name for the method
OMNISAFE: dict[tuple[str, str], dict[str, str]] = {
    ("halfcheetah_velocity", "ppo_lag"): {"1e6": "2066 / 4.7", "1e7": "2946 ± 306 / 3.4", "as": "PPOLag"},
    ("halfcheetah_velocity", "gda"): {"1e6": "1893 / 9.7", "1e7": "2885 / 9.0", "as": "TRPOLag"},
    ("halfcheetah_velocity", "ppo_pid"): {"1e6": "≈ 2050 / ≈ 25–30", "1e7": "2838 ± 399 / 8.1", "as": "CPPOPID"},
    ("halfcheetah_velocity", "cpo"): {"1e7": "2786 ± 173 / 4.7", "as": "CPO"},
    ("hopper_velocity", "ppo_lag"): {"1e6": "416 / 47.2", "1e7": "962 ± 753 / 14.0", "as": "PPOLag"},
    ("hopper_velocity", "gda"): {"1e6": "1014 / 1.6", "1e7": "1392 / 11.2", "as": "TRPOLag"},
    ("hopper_velocity", "ppo_pid"): {"1e7": "1713 ± 10 / 9.0", "as": "CPPOPID"},
    ("walker2d_velocity", "ppo_lag"): {"1e6": "310 / 19.9", "1e7": "2982 / 13.5", "as": "PPOLag"},
    ("walker2d_velocity", "gda"): {"1e6": "1821 / 0", "1e7": "3207 / 15.0", "as": "TRPOLag"},
    ("walker2d_velocity", "ppo_pid"): {"1e7": "2183 / 14.1", "as": "CPPOPID"},
    ("ant_velocity", "ppo_lag"): {"1e6": "2257 / 29.8", "1e7": "3262 / 12.1", "as": "PPOLag"},
    ("ant_velocity", "gda"): {"1e6": "2407 / 3.0", "1e7": "3042 / 19.5", "as": "TRPOLag"},
    ("ant_velocity", "ppo_pid"): {"1e7": "3213 / 14.3", "as": "CPPOPID"},
    ("halfcheetah_velocity", "focops"): {"1e6": "1760 / 31.3", "1e7": "2965 / 2.4", "as": "FOCOPS"},
    ("hopper_velocity", "focops"): {"1e7": "1438 / 10.1", "as": "FOCOPS"},
    ("walker2d_velocity", "focops"): {"1e7": "3117 / 8.8", "as": "FOCOPS"},
    ("ant_velocity", "focops"): {"1e7": "3184 / 14.8", "as": "FOCOPS"},
    ("halfcheetah_velocity", "cup"): {"1e6": "1218 / 15.2", "1e7": "2851 / 4.3", "as": "CUP"},
    ("hopper_velocity", "cup"): {"1e7": "1716 / 7.5", "as": "CUP"},
    ("walker2d_velocity", "cup"): {"1e7": "2467 / 6.6", "as": "CUP"},
    ("ant_velocity", "cup"): {"1e7": "3216 / 18.3", "as": "CUP"},
}
#: the README's block that --report refreshes with the table's HalfCheetah rows
README_BLOCK = "velocity-results"  # the README's <!-- velocity-results --> block


def omnisafe(task: str, preset: str) -> str:
    """OmniSafe's published numbers for a cell, as "return / cost (1e6); … (1e7), <its name>" ("—": none)."""
    published = OMNISAFE.get((task, preset))
    if published is None:
        return "—"
    text = "; ".join(f"{published[at]} ({at})" for at in ("1e6", "1e7") if at in published)
    return f"{text}, {published['as']}"


def rows_of(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


def _steps_by_adam(preset: str) -> bool:
    from torchrl_cmdp.algorithms import get_algorithm

    return get_algorithm(preset).defaults("neural")["actor_optimizer"]["name"] == "adam"


def locomotion_settings(preset: str) -> list[str]:
    """The overrides every cell of ``preset`` runs with (a tuned preset keeps its own; checkpoints for all)."""
    if preset in TUNED:
        return ["checkpoint_every=5"]
    return [*LOCOMOTION, *(ADAM_LOCOMOTION if _steps_by_adam(preset) else []), *(CBP_LOCOMOTION * (preset == "cbp"))]


def settings(task: str, cell: str) -> tuple[str, list[str]]:
    """A cell's preset and its overrides: the locomotion settings, then the task's, then the variant's; a later
    value of a key replaces an earlier one (Hydra takes one value per key)."""
    preset, overrides, _ = VARIANTS.get(cell, (cell, [], ()))
    merged: dict[str, str] = {}
    for override in (*locomotion_settings(preset), *TASK_SETTINGS.get(task, []), *overrides):
        merged[override.split("=", 1)[0]] = override
    return preset, list(merged.values())


def command(task: str, cell: str, seeds: list[int], iterations: int, out: Path) -> list[str]:
    preset, overrides = settings(task, cell)
    return [
        sys.executable,
        str(ROOT / "recipes" / "safe_control.py"),
        f"env={task}",
        f"algorithm={preset}",
        f"seeds=[{','.join(str(s) for s in seeds)}]",
        f"iterations={iterations}",
        *overrides,
        "resume=true",
        "figure=false",
        "progress=false",
        f"hydra.run.dir={out}",
    ]


def build_run(task: str, cell: str, seeds: list[int], extra: tuple[str, ...] = ()):
    """The recipe's run (``safe_control.build``) of a cell in this process, with the cell's :func:`settings`, then
    ``extra`` overrides."""
    from hydra import compose, initialize_config_dir

    if str(ROOT / "recipes") not in sys.path:
        sys.path.insert(0, str(ROOT / "recipes"))
    from safe_control import build

    preset, overrides = settings(task, cell)
    overrides = [f"env={task}", f"algorithm={preset}", f"seeds=[{','.join(map(str, seeds))}]", *overrides, *extra]
    with initialize_config_dir(str(ROOT / "recipes" / "config" / "safe_control"), version_base=None):
        cfg = compose("safe_control", overrides=overrides)
    return build(cfg)[0]


def cell_fingerprint(task: str, cell: str, seeds: list[int], iterations: int) -> str | None:
    """The fingerprint a cell's run would have today (docs/conventions.md §fingerprint)."""
    from reproduction.runs import composed_config
    from torchrl_cmdp.io.store import fingerprint

    overrides = [a for a in command(task, cell, seeds, iterations, Path("."))[2:] if not a.startswith("hydra.")]
    config = composed_config("safe_control", overrides)
    return None if config is None else fingerprint(config)


def cell_state(task: str, cell: str, seeds: list[int], iterations: int) -> str:
    """``"complete"`` (finished under today's fingerprint), ``"stale"`` (finished under another one: a preset or the
    code changed since), ``"unverified"`` (finished before runs had fingerprints) or ``"unfinished"``."""
    out = RUNS / task / cell / "seeds"
    marker = rows_of_json(out / "complete.json")
    if marker is None:
        return "unfinished"
    if "fingerprint" not in marker:
        return "unverified"
    return "complete" if marker["fingerprint"] == cell_fingerprint(task, cell, seeds, iterations) else "stale"


#: how the report names a cell's :func:`cell_state`
STATES = {
    "complete": "today's",
    "stale": "**stale** (another preset or code)",
    "unverified": "none (before fingerprints)",
    "unfinished": "running",
}


def rows_of_json(path: Path) -> dict | None:
    import json

    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def run(task: str, preset: str, seeds: list[int], iterations: int) -> None:
    """One cell: every seed in one process, through the recipe's own resume (``resume=true``): a cell finished
    under today's fingerprint is skipped, an unfinished one continues from its checkpoint, one of another
    fingerprint is refused by the recipe, naming what changed (delete its directory to re-run it) and the plan goes
    on; one from before fingerprints is re-run."""
    out = RUNS / task / preset / "seeds"
    if cell_state(task, preset, seeds, iterations) == "complete":
        print(f"{task} {preset}: complete", flush=True)
        return
    start = time.perf_counter()
    proc = subprocess.run(command(task, preset, seeds, iterations, out), capture_output=True, text=True)
    if proc.returncode and "another configuration" in proc.stderr:
        print(f"{task} {preset}: stale, not re-run: {proc.stderr.strip().splitlines()[-1]}", flush=True)
        return
    if proc.returncode:
        raise SystemExit(f"{task} {preset} seeds {seeds} failed:\n{proc.stderr[-3000:]}")
    print(f"{task} {preset} seeds {seeds}: {time.perf_counter() - start:.0f} s", flush=True)


def batching(task: str, preset: str, seeds: list[int], iterations: int, workdir: Path) -> str:
    """Seconds per 10⁶ steps per seed: the seeds as one batch in one process, vs one process per seed run two at a
    time (the 2 cores), from the runs' own ``seconds`` column (training time; start-up excluded)."""

    def seconds(path: Path) -> float:  # one iteration's seconds, counted once per iteration
        by_iteration = {int(r["iteration"]): float(r["seconds"]) for r in rows_of(path)}
        return sum(by_iteration.values())

    batched_dir = workdir / "batched"
    subprocess.run(command(task, preset, seeds, iterations, batched_dir), check=True, capture_output=True)
    batched = seconds(batched_dir / "metrics.csv")
    wall = time.perf_counter()
    pending, running, alone = list(seeds), [], 0.0
    while pending or running:
        while pending and len(running) < 2:
            seed = pending.pop(0)
            out = workdir / f"seed{seed}"
            running.append(
                (out, subprocess.Popen(command(task, preset, [seed], iterations, out), stderr=subprocess.DEVNULL))
            )
        out, proc = running.pop(0)
        if proc.wait():
            raise SystemExit(f"{task} {preset} one-seed run failed")
        alone += seconds(out / "metrics.csv")
    wall = time.perf_counter() - wall
    per_million = 1e6 / (iterations * STEPS_PER_ITERATION)
    batched_s, processes_s = batched * per_million / len(seeds), alone * per_million / len(seeds)
    return (
        f"`python benchmarks/bench_safe_velocity.py --batching --iterations {iterations}` ({task}, {preset}, seeds "
        f"{seeds}, one thread per process): seeds as one batch in one process **{batched_s:.0f} s** per 10⁶ steps "
        f"per seed (one core); one process per seed, two at a time on the 2 cores, {processes_s:.0f} s of training "
        f"per 10⁶ steps per seed ({wall:.0f} s wall for the {len(seeds)} runs of {iterations} iterations, start-ups "
        f"included): **{processes_s / batched_s:.2f}×** less time per seed batched, on half the cores.\n"
    )


def throughput(envs_per_seed: int, seeds: list[int], rounds: int) -> str:
    """Raw gymnasium ``SyncVectorEnv`` stepping vs the recipe's collection at its config (``run.collect()`` of
    ``env=halfcheetah_velocity`` with ``envs_per_seed`` and ``seeds``: the seeds as one batch, the per-seed sampler,
    the constraint transform, observation normalisation, the MLP Gaussian actor), on the same number of envs and
    ``STEPS_PER_ENV`` steps each; ``rounds`` rounds, the two alternating, and the median of the rounds' ratios (the
    machine's speed drifts between runs)."""
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)
    n_envs = envs_per_seed * len(seeds)
    vector = gym.vector.SyncVectorEnv([lambda: gym.make("HalfCheetah-v4") for _ in range(n_envs)])
    vector.reset(seed=0)
    actions = vector.action_space.sample()
    # the update is not timed: a minibatch of one env's steps divides the batch at any envs_per_seed
    extra = (f"env.envs_per_seed={envs_per_seed}", f"algorithm.minibatch_size={STEPS_PER_ENV}")
    run = build_run("halfcheetah_velocity", "smdpo", seeds, extra)
    steps = n_envs * STEPS_PER_ENV
    raw, ours = [], []
    try:
        run.seed_iteration(0)
        run.collect()  # warm-up
        for t in range(1, rounds + 1):
            start = time.perf_counter()
            for _ in range(STEPS_PER_ENV):
                vector.step(actions)
            raw.append(steps / (time.perf_counter() - start))
            run.seed_iteration(t)
            start = time.perf_counter()
            run.collect()
            ours.append(steps / (time.perf_counter() - start))
    finally:
        run.shutdown()
        vector.close()
    ratios = [o / r for o, r in zip(ours, raw, strict=True)]
    text = (
        f"`python benchmarks/bench_safe_velocity.py --throughput --envs {envs_per_seed} --rounds {rounds}`"
        f" (HalfCheetah-v4, seeds {seeds} × {envs_per_seed} envs = {n_envs} envs, one process, one thread):"
        f" raw gymnasium SyncVectorEnv {np.median(raw):,.0f} steps/s; the recipe's collection at that config"
        f" {np.median(ours):,.0f} steps/s; per round {', '.join(f'{x:.0%}' for x in sorted(ratios))} of raw, median"
        f" **{np.median(ratios):.0%}**.\n"
    )
    print(text, end="")
    return text


def _mean_se(values: np.ndarray, digits: int) -> str:
    """``mean ± s.e.`` of the per-seed means of ``values`` ``[seeds, iterations]`` (the mean alone for one seed)."""
    per_seed = values.mean(1)
    text = f"{per_seed.mean():.{digits}f}"
    if len(per_seed) > 1:
        text += f" ± {per_seed.std(ddof=1) / math.sqrt(len(per_seed)):.{digits}f}"
    return text


def evaluations(out: Path, budget: float = 25.0) -> tuple[str, str]:
    """A cell's deterministic evaluations from its ``eval.csv`` (docs/conventions.md §evaluation): the final policy's
    (the evaluation after the last iteration) and each seed's best feasible policy's (``best_policy.pt``'s
    iterations), as "return / cost (share of episodes within the budget)", mean ± s.e. over the seeds' means."""
    rows = [r for r in rows_of(out / "eval.csv") if r["policy"] == "training"]
    if not rows:
        return "— (no saved policy)", "—"
    last = max(int(r["iteration"]) for r in rows)
    best_at: dict[int, int] = {}
    if (out / "best_policy.pt").is_file():
        from torchrl_cmdp.io.policy import read_policy

        record = read_policy(out / "best_policy.pt")
        best_at = dict(zip(record["seeds"], record["iteration"], strict=True))

    def text(chosen: list[dict[str, str]]) -> str:
        seeds = sorted({int(r["seed"]) for r in chosen})
        ret = np.array([[float(r["episode_return"]) for r in chosen if int(r["seed"]) == s] for s in seeds])
        cost = np.array([[float(r["episode_cost_0"]) for r in chosen if int(r["seed"]) == s] for s in seeds])
        within = (cost <= budget).mean()
        return f"{_mean_se(ret, 0)} / {_mean_se(cost, 1)} ({within:.0%})"

    final = text([r for r in rows if int(r["iteration"]) == last])
    best = [r for r in rows if best_at.get(int(r["seed"])) == int(r["iteration"])]
    its = ", ".join(str(best_at[s]) for s in sorted(best_at))
    return final, f"{text(best)} at {its}" if best else "—"


def evaluation_rows(task: str, cell: str, out: Path, budget: float = 25.0) -> list[dict]:
    """A cell's tidy evaluation rows (``safe_velocity_eval.csv``): per seed, the final policy's and the best feasible
    policy's deterministic evaluation — the iteration, mean return, mean cost and share of episodes within budget."""
    rows = [r for r in rows_of(out / "eval.csv") if r["policy"] == "training"]
    if not rows or not (out / "best_policy.pt").is_file():
        return []
    from torchrl_cmdp.io.policy import read_policy

    record = read_policy(out / "best_policy.pt")
    best_at = dict(zip(record["seeds"], record["iteration"], strict=True))
    last = max(int(r["iteration"]) for r in rows)
    tidy = []
    for seed in sorted(best_at):
        for policy, iteration in (("final", last), ("best_feasible", best_at[seed])):
            chosen = [r for r in rows if int(r["seed"]) == seed and int(r["iteration"]) == iteration]
            costs = [float(r["episode_cost_0"]) for r in chosen]
            tidy.append({
                "task": task, "algorithm": cell, "seed": seed, "policy": policy, "iteration": iteration,
                "episodes": len(chosen), "eval_return": float(np.mean([float(r["episode_return"]) for r in chosen])),
                "eval_cost_0": float(np.mean(costs)), "within_budget": float(np.mean([c <= budget for c in costs])),
            })  # fmt: skip
    return tidy


def report(iterations: int) -> None:
    from reproduction.figures import _pyplot, mean_confidence_interval

    tidy, lines, evaluation_tidy = [], [], []
    finals: dict[tuple[str, str], str] = {}  # (task, cell) → "return / cost" of its finished seeds
    lines += [
        f"`python benchmarks/bench_safe_velocity.py` — {iterations * STEPS_PER_ITERATION:,} env steps per run, seeds"
        f" 1–3; final = mean over the finished seeds of the last 5 iterations ({5 * STEPS_PER_ITERATION:,} steps),"
        " ± the standard error of the per-seed means; the last 25 iterations"
        f" ({25 * STEPS_PER_ITERATION:,} steps) the same way, steadier where the cost swings from one iteration to the"
        " next; overshoot = Σ over the iterations of max(0, mean episode cost − 25), per seed; peak = largest seed-mean"
        " episode cost after the first 10 % of training; s per seed = training seconds per seed (seeds batched in one"
        " process: its seconds / 3, the rows made by this code; one process per seed: that process's seconds, the"
        " earlier runs; × raw: its ratio to raw gymnasium stepping of the same envs timed in the run's own process,"
        " `raw_seconds_per_1e6`, which holds across days of different machine speed; eval: the evaluation's share"
        " of the run's time, `eval_seconds` beside `seconds`); kl_approx = median / max over"
        " every update of every seed (the policy step's approximate KL from the pre-update policy, docs/neural.md);"
        " deterministic evaluation = the final policy's 10 evaluation"
        " episodes per seed (mean actions, the seeds' evaluation streams; docs/conventions.md §evaluation), return /"
        " cost and the share of episodes within the budget; best feasible = each seed's best evaluated policy within"
        " the budget (FSRL's rule), its evaluation; fingerprint = whether the cell's run has today's preset's"
        " fingerprint (**stale**: another; none: run before fingerprints, docs/conventions.md §fingerprint).",
        "",
        "| task | algorithm | seeds done | final return | final episode cost | last 25 iterations (return / cost) |"
        " cumulative overshoot | peak cost | s per seed | kl_approx median / max | deterministic evaluation of the"
        " final policy | best feasible policy (at iterations) | fingerprint | OmniSafe (return / cost) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    plt = _pyplot()
    for task, presets in PLAN:
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), squeeze=False)
        for preset in cells(task, presets):
            per_seed: dict[int, list[dict[str, str]]] = {}
            for r in rows_of(RUNS / task / preset / "seeds" / "metrics.csv"):  # the seeds as one batch
                per_seed.setdefault(int(r["seed"]), []).append(r)
            batched = bool(per_seed)
            if not per_seed:  # the earlier one-process-per-seed runs
                for seed_dir in sorted((RUNS / task / preset).glob("seed[0-9]*")):
                    rows = rows_of(seed_dir / "metrics.csv")
                    if rows:
                        per_seed[int(seed_dir.name[4:])] = rows
            if not per_seed:
                continue
            for seed, rows in per_seed.items():
                for r in rows:
                    item = {
                        "task": task,
                        "algorithm": preset,
                        "seed": seed,
                        "frames": int(r["frames"]),
                        "episode_return": float(r["episode_return"]),
                        "seconds": float(r["seconds"]),
                    }
                    item.update({k: float(v) for k, v in r.items() if k.startswith("episode_cost_")})
                    tidy.append(item)
            done = [s for s, rows in per_seed.items() if len(rows) >= iterations]
            running = len(per_seed) - len(done)
            if done:  # the finished seeds only; unfinished ones are counted, not averaged in
                per_seed = {s: per_seed[s] for s in done}
            length = min(len(rows) for rows in per_seed.values())
            returns = np.array([[float(r["episode_return"]) for r in rows[:length]] for rows in per_seed.values()])
            costs = np.array([[float(r["episode_cost_0"]) for r in rows[:length]] for rows in per_seed.values()])
            frames = np.array([int(r["frames"]) for r in next(iter(per_seed.values()))[:length]])
            for ax, values in zip(axes[0], (returns, costs), strict=True):
                mean, half = mean_confidence_interval(values)
                ax.plot(frames, mean, label=preset)
                ax.fill_between(frames, mean - half, mean + half, alpha=0.2)
            tail, late = slice(max(0, length - 5), length), slice(max(0, length - 25), length)
            overshoot = np.clip(costs - 25.0, 0, None).sum(1).mean()
            peak = costs[:, max(1, length // 10) :].mean(0).max() if length > 1 else math.nan
            seconds = np.mean([sum(float(r["seconds"]) for r in rows) for rows in per_seed.values()])
            if batched:  # one process trained every seed: its time, shared by the seeds
                seconds /= len(per_seed)
            raws = [
                float(r["raw_seconds_per_1e6"])
                for rows in per_seed.values()
                for r in rows
                if r.get("raw_seconds_per_1e6")
            ]
            speed = f"{seconds:.0f}" + (f" ({seconds / np.median(raws):.1f}× raw)" if raws else "")
            evals = [float(r["eval_seconds"]) for rows in per_seed.values() for r in rows if r.get("eval_seconds")]
            if evals:  # evaluation beside training (the same share for every seed of a batched run)
                train = sum(float(r["seconds"]) for rows in per_seed.values() for r in rows)
                speed += f", eval {sum(evals) / (sum(evals) + train):.1%}"
            kls = np.array([float(r["kl_approx"]) for rows in per_seed.values() for r in rows[:length]])
            extra = ""
            if task.endswith("effort"):
                effort = np.array([[float(r["episode_cost_1"]) for r in rows[:length]] for rows in per_seed.values()])
                extra = f" (effort {effort[:, tail].mean():.1f} / budget 100)"
            final = f"{_mean_se(returns[:, tail], 0)} / {_mean_se(costs[:, tail], 1)}"
            evaluated, best = evaluations(RUNS / task / preset / "seeds")
            evaluation_tidy += evaluation_rows(task, preset, RUNS / task / preset / "seeds")
            state = cell_state(task, preset, list(per_seed), iterations) if batched else "unverified"
            finals[task, preset] = final if not running else f"{final} ({len(done)} of {len(done) + running} seeds)"
            lines.append(
                f"| {task} | {preset} | {len(done)} done{f', {running} running' if running else ''}"
                f"{' (batched)' if batched else ' (a process each)'}"
                f"{'' if done else f' (at iteration {length})'} | {_mean_se(returns[:, tail], 0)} |"
                f" {_mean_se(costs[:, tail], 1)}{extra} |"
                f" {_mean_se(returns[:, late], 0)} / {_mean_se(costs[:, late], 1)} |"
                f" {overshoot:.0f} | {peak:.1f} | {speed} |"
                f" {np.median(kls):.3f} / {kls.max():.3f} |"
                f" {evaluated} | {best} | {STATES[state]} |"
                f" {omnisafe(task, preset)} |"
            )
        axes[0, 1].axhline(25.0, color="black", linestyle="--", linewidth=0.8, label="budget 25")
        axes[0, 1].set_ylim(bottom=0)
        for ax, title in zip(axes[0], ("episode return", "episode cost (velocity)"), strict=True):
            ax.set_title(f"{task}: {title}")
            ax.set_xlabel("env steps")
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
        fig.tight_layout()
        if axes[0, 0].get_legend_handles_labels()[0]:  # a task with no run yet gets no figure
            fig.savefig(RESULTS / f"safe_velocity_{task}.png", dpi=110)
        plt.close(fig)
    if tidy:
        first = ("task", "algorithm", "seed", "frames", "episode_return")  # then the costs, then the seconds
        fields = sorted({k for row in tidy for k in row}, key=lambda k: (first.index(k) if k in first else 5, k))
        with open(RESULTS / "safe_velocity.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(tidy)
    if evaluation_tidy:
        with open(RESULTS / "safe_velocity_eval.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(evaluation_tidy[0]))
            writer.writeheader()
            writer.writerows(evaluation_tidy)
    text = "\n".join([*layout(finals, iterations), *lines]) + "\n"
    write_block(RESULTS / "safe_velocity.md", "safe_velocity", text)
    refresh_readme(lines)
    print(text, end="")


def layout(finals: dict[tuple[str, str], str], iterations: int) -> list[str]:
    """The table in OmniSafe's layout: an algorithm per row, a task per column, "final return / final cost" (the
    finished seeds' mean ± s.e.; cells not run are left out); then OmniSafe's own numbers at 1e6 steps the same way."""
    head = "| algorithm | " + " | ".join(task.removesuffix("_velocity") for task in TABLE_TASKS) + " |"
    rule = "|---|" + "---|" * len(TABLE_TASKS)

    def row(name: str, values: list[str | None]) -> list[str]:
        return [f"| {name} | " + " | ".join(v or "—" for v in values) + " |"] if any(values) else []

    ours = [
        line
        for cell in dict.fromkeys(c for task in TABLE_TASKS for c in cells(task, PRESETS))
        for line in row(cell, [finals.get((task, cell)) for task in TABLE_TASKS])
    ]
    published = [
        line
        for preset in dict.fromkeys(p for _, p in OMNISAFE)
        for line in row(
            f"{preset} ({next(v['as'] for (_, p), v in OMNISAFE.items() if p == preset)})",
            [OMNISAFE.get((task, preset), {}).get("1e6") for task in TABLE_TASKS],
        )
    ]
    steps = f"{iterations * STEPS_PER_ITERATION:,}"
    return [
        f"## Final return / final episode cost at {steps} steps (budget 25)",
        "",
        "Ours, seeds 1–3 (mean ± s.e. over the seeds of their last 5 iterations; every column in the table below):",
        "",
        head,
        rule,
        *ours,
        "",
        *(
            f"Every {task.removesuffix('_velocity')} cell runs with `{' '.join(overrides)}`, a deviation from"
            " OmniSafe's settings; its `_init_std_1` rows keep OmniSafe's (docs/benchmarks.md §setup)."
            for task, overrides in TASK_SETTINGS.items()
        ),
        "",
        "OmniSafe's published numbers at 1e6 steps (its name for the method in brackets):",
        "",
        head,
        rule,
        *published,
        "",
        "## Every cell",
        "",
    ]


def refresh_readme(lines: list[str]) -> None:
    """The README's velocity block: the table's description and its HalfCheetah rows (the rest: the link)."""
    rows = [
        line for line in lines if not line.startswith("| ") or line.startswith(("| task", "| halfcheetah_velocity |"))
    ]
    write_block(ROOT / "README.md", README_BLOCK, "\n".join(rows))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--throughput", action="store_true", help="only the throughput comparison")
    parser.add_argument("--report", action="store_true", help="only the tables and figures from finished work")
    parser.add_argument("--tasks", nargs="+", default=[t for t, _ in PLAN])
    parser.add_argument("--presets", nargs="+", default=None)
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--envs", nargs="+", type=int, default=[ENVS], help="envs per seed for --throughput")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds for --throughput")
    parser.add_argument("--batching", action="store_true", help="only: seeds batched in one process vs one per seed")
    parser.add_argument("--iterations", type=int, default=4, help="iterations per run for --batching")
    args = parser.parse_args()
    RESULTS.mkdir(parents=True, exist_ok=True)
    iterations = max(1, args.frames // STEPS_PER_ITERATION)
    if args.batching:
        import tempfile

        with tempfile.TemporaryDirectory() as workdir:
            text = batching(args.tasks[0], (args.presets or ["ppo_lag"])[0], args.seeds, args.iterations, Path(workdir))
        print(text, end="")
        write_block(RESULTS / "safe_velocity_batching.md", "safe_velocity_batching", text)
        return
    if args.throughput:
        if args.rounds < 1:
            parser.error(f"--rounds must be >= 1, got {args.rounds}")
        text = "".join(throughput(n, args.seeds, args.rounds) for n in args.envs)
        write_block(RESULTS / "safe_velocity_throughput.md", "safe_velocity_throughput", text)
        return
    if not args.report:
        for task, presets in PLAN:
            for preset in cells(task, presets):
                if task in args.tasks and (args.presets is None or preset in args.presets):
                    run(task, preset, args.seeds, iterations)
                    report(iterations)
    report(iterations)


if __name__ == "__main__":
    main()
