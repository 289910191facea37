"""Wall time of the reference code's full model-based sweep (sMDPO 180 configurations, GDA 25, CBP 9; × 5 seeds, T =
1500)
through the Hydra sweep path: `recipes/gridworld.py +sweep=model_based` with the joblib launcher (issue #5 target:
under 2 minutes on two cores; the reference code: ≈70 min of single-core jobs plus cluster queueing).

    python benchmarks/bench_sweep.py                 # γ = 0.9, 2 joblib workers with one torch thread each
    python benchmarks/bench_sweep.py --gammas 0.9,0.8,0.7
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEED_MINUTES = 70.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gammas", default="0.9")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        command = [
            sys.executable,
            str(ROOT / "recipes" / "gridworld.py"),
            "+sweep=model_based",
            "hydra/launcher=joblib",
            f"hydra.launcher.n_jobs={args.jobs}",
            f"env.gamma={args.gammas}",
            "threads=1",
            "progress=false",
            f"hydra.sweep.dir={tmp}/sweep",
        ]
        start = time.perf_counter()
        subprocess.run(command, check=True, cwd=tmp, capture_output=True)
        seconds = time.perf_counter() - start
        runs = sorted(p.name for p in Path(tmp, "sweep").iterdir() if (p / "complete.json").is_file())
        start = time.perf_counter()
        subprocess.run(command, check=True, cwd=tmp, capture_output=True)
        resumed = time.perf_counter() - start
    n_gammas = len(args.gammas.split(","))
    seed = SEED_MINUTES * 60 * n_gammas
    print(f"{len(runs)} jobs ({', '.join(runs)})")
    print(f"sweep  ours {seconds:6.1f} s (with start-up)   seed {seed:6.0f} s   speed-up {seed / seconds:5.0f}x")
    print(f"re-run with every job complete (all skipped): {resumed:5.1f} s")


if __name__ == "__main__":
    main()
