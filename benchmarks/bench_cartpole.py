"""CartPole timings (issue #4 targets): one full run per algorithm and the collector throughput of the envs.

    python benchmarks/bench_cartpole.py                     # 150 iterations, 50 trajectories, 5 seeds
    python benchmarks/bench_cartpole.py --runs gda smdpo:init_std=0
    python benchmarks/bench_cartpole.py --skip-runs         # only the throughput comparison

The reference code's code needs ≈2 min per iteration per seed (≈5 h per run; docs/reference.md §7). Prints each run's
last-20-iteration
return and CVs (mean of the 5 seeds) beside its time, and the first iteration at which the mean of the seeds
reaches the issue's level (return ≥ 75, both CVs ≤ 0) — the paper claims sMDPO gets there first.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch
from torchrl.collectors import Collector
from torchrl.envs import GymEnv, TransformedEnv
from torchrl.envs.utils import RandomPolicy

from reproduction.runs import recipe_defaults
from torchrl_cmdp.envs.cartpole import CartPoleCMDP
from torchrl_cmdp.transforms import cartpole_constraints

ROOT = Path(__file__).resolve().parents[1]
sys.path.append(str(ROOT / "recipes"))
import cartpole  # noqa: E402  (recipes/cartpole.py: the run a user launches)

SEED_SECONDS_PER_ITERATION = 120.0
TARGET_RETURN = 75.0


def parse_run(spec: str) -> tuple[str, dict[str, float]]:
    """``"smdpo:init_std=0,eta=1"`` → ``("smdpo", {"init_std": 0.0, "eta": 1.0})``."""
    name, _, rest = spec.partition(":")
    overrides = dict(item.split("=", 1) for item in rest.split(",") if item)
    return name, {k: float(v) for k, v in overrides.items()}


def first_iteration_at_target(table) -> int | None:
    """The first iteration whose mean over seeds has return ≥ 75 and both CVs ≤ 0 (None: never)."""
    for i in sorted(set(table["iteration"].tolist())):
        row = table.where(table["iteration"] == i)
        if row["return"].mean() >= TARGET_RETURN and row["cv_0"].mean() <= 0 and row["cv_1"].mean() <= 0:
            return int(i)
    return None


def collector_rate(env, frames: int, batches: int = 3) -> float:
    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=frames, total_frames=-1)
    iterator = iter(collector)
    next(iterator)  # warm-up
    start = time.perf_counter()
    for _ in range(batches):
        next(iterator)
    rate = batches * frames / (time.perf_counter() - start)
    collector.shutdown()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=150)
    parser.add_argument("--trajectories", type=int, default=50)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--runs", nargs="+", default=["smdpo", "smdpo:init_std=0", "gda", "cbp"], help="algorithm[:name=value,...]"
    )
    parser.add_argument("--skip-runs", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    seeds = [1, 2, 3, 4, 5]
    if not args.skip_runs:
        print(f"# full runs: T = {args.iterations}, N = {args.trajectories}, seeds = {seeds} (target < 180 s)")
        for spec in args.runs:
            algorithm, overrides = parse_run(spec)
            start = time.perf_counter()
            cfg = {
                **recipe_defaults(ROOT / "recipes" / "config" / "cartpole" / "cartpole.yaml"),
                "algorithm": {"name": algorithm, **overrides},
                "seeds": seeds,
                "iterations": args.iterations,
                "trajectories": args.trajectories,
                **{"progress": False, "figure": False, "checkpoint_every": 0, "resume": False},
            }
            with tempfile.TemporaryDirectory() as run_dir:
                table = cartpole.experiment(cfg, run_dir)
            seconds = time.perf_counter() - start
            last = table.where(table["iteration"] >= args.iterations - 20)
            seed_seconds = SEED_SECONDS_PER_ITERATION * args.iterations * len(seeds)
            print(
                f"{spec:18s} ours {seconds:6.1f} s   seed {seed_seconds:7.0f} s   speed-up per seed "
                f"{seed_seconds / seconds:6.0f}x   last-20 return {last['return'].mean():5.1f}  "
                f"CV1 {last['cv_0'].mean():5.2f}  CV2 {last['cv_1'].mean():5.2f}   "
                f"first at target: {first_iteration_at_target(table)}"
            )
    print("\n# collector throughput with the same constraint transform, random actions (target ratio >= 100)")
    torch_env = TransformedEnv(CartPoleCMDP(batch_size=(1024,), seed=0), cartpole_constraints())
    torch_rate = collector_rate(torch_env, 1024 * 100)
    gym_env = TransformedEnv(GymEnv("CartPole-v1"), cartpole_constraints())
    gym_rate = collector_rate(gym_env, 2000)
    print(
        f"CartPoleCMDP [1024]: {torch_rate / 1e3:8.1f} k/s   GymEnv: {gym_rate / 1e3:6.2f} k/s   "
        f"ratio {torch_rate / gym_rate:6.0f}x"
    )


if __name__ == "__main__":
    main()
