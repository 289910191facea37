"""Which `threads=` (torch's intra-op threads) default is fastest per recipe on this machine, alone and beside a
busy core (issue #15); for the model-free gridworld also `workers=` (the TD estimator's threads, torch at one).

    python benchmarks/bench_threads.py                 # every recipe's main job (shortened), 1 and 2 threads
    python benchmarks/bench_threads.py --repeats 3     # median of 3 launches per cell
    python benchmarks/bench_threads.py --only model-free

Each cell is the wall time of one launch of the recipe as a user runs it (imports included), with its defaults
except a shorter horizon. "One core busy" runs the same launch while another process keeps one core busy (a second
job, a test run, an editor's indexer), "two cores busy" beside two such processes (every core of this machine
taken), the situations docs/conventions.md §threads warns about.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: job → (recipe, overrides that shorten its main job, the setting varied); the rest is the recipe's default
JOBS = {
    "gridworld (model-based, T = 1500)": ("gridworld", [], "threads"),
    "gridworld (model-free, n = 3000, T = 150)": ("gridworld", ["estimator=td", "iterations=150"], "threads"),
    "gridworld (model-free, n = 3000, T = 150), threads=1": (
        "gridworld",
        ["estimator=td", "iterations=150", "threads=1"],
        "workers",
    ),
    "cartpole (sMDPO, T = 10)": ("cartpole", ["iterations=10"], "threads"),
    "cartpole (GDA, T = 10)": ("cartpole", ["algorithm=gda", "iterations=10"], "threads"),
    "safe_control (sMDPO, 8 iterations)": ("safe_control", ["iterations=8"], "threads"),
}
BUSY = "while True:\n    pass\n"
#: load → (spinning processes beside the launch, its name in the table)
LOADS = {"alone": (0, "alone"), "busy": (1, "one core busy"), "two_busy": (2, "two cores busy")}


def launch(recipe: str, overrides: list[str], setting: str, value: int) -> float:
    fixed = ["workers=1"] if recipe == "gridworld" and setting == "threads" else []  # one knob at a time
    with tempfile.TemporaryDirectory() as tmp:
        command = [sys.executable, str(ROOT / "recipes" / f"{recipe}.py"), *overrides, *fixed, f"{setting}={value}",
                   "progress=false", "figure=false", "checkpoint_every=0", f"hydra.run.dir={tmp}/run"]  # fmt: skip
        start = time.perf_counter()
        proc = subprocess.run(command, cwd=tmp, capture_output=True, text=True)
        seconds = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{proc.stdout}\n{proc.stderr}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="the values tried")
    parser.add_argument("--only", default="", help="only the jobs whose name contains this")
    parser.add_argument("--loads", nargs="+", default=list(LOADS), choices=list(LOADS))
    args = parser.parse_args()
    print("| job | setting | load | " + " | ".join(map(str, args.threads)) + " | fastest |")
    print("|---|---|---|" + "---|" * (len(args.threads) + 1))
    for name, (recipe, overrides, setting) in JOBS.items():
        if args.only not in name:
            continue
        for load in args.loads:
            busy = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(LOADS[load][0])]
            try:
                times = {
                    t: statistics.median(launch(recipe, overrides, setting, t) for _ in range(args.repeats))
                    for t in args.threads
                }
            finally:
                for process in busy:
                    process.kill()
                    process.wait()
            fastest = min(times, key=times.get)
            cells = " | ".join(f"{times[t]:.1f} s" for t in args.threads)
            print(f"| {name} | {setting} | {LOADS[load][1]} | {cells} | {fastest} |", flush=True)


if __name__ == "__main__":
    main()
