"""How a locomotion run's cost grows with the seeds batched and the envs per seed (issue #42's item 4).

python benchmarks/bench_seed_scaling.py                       # sMDPO on HalfCheetah velocity, 3 iterations each
python benchmarks/bench_seed_scaling.py --seeds 1 3 --envs 8 --iterations 2

Each point is one run of ``recipes/safe_control.py env=halfcheetah_velocity algorithm=smdpo`` with ``seeds`` batched
and ``env.envs_per_seed`` envs (one thread, no evaluation, no checkpoint), from its own ``metrics.csv``: the
per-seed CPU-seconds and seconds per 10⁶ steps of its iterations after the first (the first pays for warm-up), and
their ratio to raw gymnasium stepping of the same envs timed in the run's process (``raw_seconds_per_1e6``,
docs/neural.md §speed). Writes ``benchmarks/results/safe_velocity_scaling.md``.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from torchrl_cmdp.io.files import write_block

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def point(seeds: int, envs: int, iterations: int, workdir: Path) -> dict[str, float]:
    """One run's per-seed cost per 10⁶ steps (its iterations after the first) and its ratio to raw stepping."""
    out = workdir / f"s{seeds}_e{envs}"
    cmd = [
        sys.executable, str(ROOT / "recipes" / "safe_control.py"), "env=halfcheetah_velocity", "algorithm=smdpo",
        f"seeds=[{','.join(str(s) for s in range(1, seeds + 1))}]", f"env.envs_per_seed={envs}",
        f"iterations={iterations}", "eval_every=0", "checkpoint_every=0", "progress=false", "figure=false",
        f"hydra.run.dir={out}",
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"seeds={seeds} envs={envs} failed:\n{proc.stderr[-2000:]}")
    with open(out / "metrics.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["seed"] == "1" and int(r["iteration"]) >= 1]
    steps_per_seed = len(rows) * envs * 1000  # 1000 steps per env and iteration
    per_million = 1e6 / steps_per_seed / seeds  # a batched run's time is shared by its seeds
    cpu = sum(float(r["cpu_seconds"]) for r in rows) * per_million
    wall = sum(float(r["seconds"]) for r in rows) * per_million
    raw = float(np.median([float(r["raw_seconds_per_1e6"]) for r in rows]))
    return {"seeds": seeds, "envs": envs, "cpu": cpu, "wall": wall, "raw": raw, "ratio": cpu / raw}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 3, 8])
    parser.add_argument("--envs", nargs="+", type=int, default=[8, 24, 48])
    parser.add_argument("--iterations", type=int, default=3)
    args = parser.parse_args()
    if args.iterations < 2:
        parser.error(f"--iterations must be >= 2 (the first is warm-up), got {args.iterations}")
    grid = [(s, 8) for s in args.seeds] + [(3, e) for e in args.envs if e != 8]
    with tempfile.TemporaryDirectory() as tmp:
        points = []
        for seeds, envs in grid:
            points.append(point(seeds, envs, args.iterations, Path(tmp)))
            p = points[-1]
            print(f"seeds {seeds} × envs {envs}: {p['cpu']:.0f} CPU-s / {p['wall']:.0f} s per seed per 1e6 steps, "
                  f"{p['ratio']:.2f}× raw ({p['raw']:.0f} s per 1e6)", flush=True)  # fmt: skip
    lines = [
        f"`python benchmarks/bench_seed_scaling.py --iterations {args.iterations}` — sMDPO's preset on HalfCheetah"
        " velocity, one thread, iterations after the first; per seed per 10⁶ steps (a batched run's time shared by"
        " its seeds); × raw = CPU-seconds over raw gymnasium stepping of the same envs in the same process.",
        "",
        "| seeds batched | envs per seed | CPU-s per seed per 10⁶ | s per seed per 10⁶ | raw s per 10⁶ | × raw |",
        "|---|---|---|---|---|---|",
        *(
            f"| {p['seeds']} | {p['envs']} | {p['cpu']:.0f} | {p['wall']:.0f} | {p['raw']:.0f} | {p['ratio']:.2f} |"
            for p in points
        ),
    ]
    write_block(RESULTS / "safe_velocity_scaling.md", "safe_velocity_scaling", "\n".join(lines))


if __name__ == "__main__":
    main()
