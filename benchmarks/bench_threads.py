"""Which `threads=` default is fastest per recipe on this machine, alone and beside a busy core (issue #15).

    python benchmarks/bench_threads.py                 # every recipe's main job (shortened), threads 1 and 2
    python benchmarks/bench_threads.py --repeats 3     # median of 3 launches per cell

Each cell is the wall time of one launch of the recipe as a user runs it (imports included), with its defaults
except a shorter horizon. "Loaded" runs the same launch while another process keeps one core busy (a second
job, a test run, an editor's indexer), the situation docs/conventions.md §threads warns about.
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

#: recipe → overrides that shorten its main job (everything else is the recipe's default)
JOBS = {
    "gridworld (model-based, T = 1500)": ("gridworld", []),
    "gridworld (model-free, n = 3000, T = 150)": ("gridworld", ["estimator=td", "iterations=150"]),
    "cartpole (sMDPO, T = 10)": ("cartpole", ["iterations=10"]),
    "cartpole (GDA, T = 10)": ("cartpole", ["algorithm=gda", "iterations=10"]),
    "safe_control (sMDPO, 8 iterations)": ("safe_control", ["iterations=8"]),
}
BUSY = "while True:\n    pass\n"


def launch(recipe: str, overrides: list[str], threads: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        command = [sys.executable, str(ROOT / "recipes" / f"{recipe}.py"), *overrides, f"threads={threads}",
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
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    print("| job | load | " + " | ".join(f"threads={t}" for t in args.threads) + " | fastest |")
    print("|---|---|" + "---|" * (len(args.threads) + 1))
    for name, (recipe, overrides) in JOBS.items():
        for loaded in (False, True):
            busy = subprocess.Popen([sys.executable, "-c", BUSY]) if loaded else None
            try:
                times = {
                    t: statistics.median(launch(recipe, overrides, t) for _ in range(args.repeats))
                    for t in args.threads
                }
            finally:
                if busy is not None:
                    busy.kill()
                    busy.wait()
            fastest = min(times, key=times.get)
            cells = " | ".join(f"{times[t]:.1f} s" for t in args.threads)
            print(f"| {name} | {'one core busy' if loaded else 'alone'} | {cells} | {fastest} |", flush=True)


if __name__ == "__main__":
    main()
