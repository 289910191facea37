"""Wall time of the model-based gridworld runs (issue #2 targets; the reference code's own times are from
docs/reference.md §7).

    python benchmarks/bench_gridworld.py                 # Table-1 runs + the whole model-based sweep grid
    python benchmarks/bench_gridworld.py --skip-grid     # only the Table-1 runs

Small batches (one run, 5 seeds) are fastest on one torch thread, the large grid batches on two.

Prints one line per measurement with the reference code's single-core time beside ours and their ratio.
"""

from __future__ import annotations

import argparse
import time

import torch

from reproduction.runs import gridworld_dual_settings
from torchrl_cmdp.envs import gridworld_model
from torchrl_cmdp.estimators import EstimatorConfig
from torchrl_cmdp.trainers import run_tabular_sweep

SEEDS = [1, 2, 3, 4, 5]
#: The reference code, timed on this machine kind with one core, per seed and T = 1500 (docs/reference.md §7).
SEED_SECONDS_PER_RUN = {"smdpo": 1.8, "gda": 1.2, "cbp": 4.9}
SEED_GRID_MINUTES = 70.0
#: The reference code's model-based sweep grid (docs/reference.md §6).
GRIDS = {
    "smdpo": {
        "eta": [0.1, 1.0, 10.0],
        "dual.lr": [1e-4, 1e-3, 1e-2, 0.1, 1.0],
        "actor_optimizer.lr": [1e-3, 0.01, 0.1, 1.0],
        "inner_steps": [1, 10, 100],
    },
    "gda": {"actor_optimizer.lr": [1e-4, 1e-3, 1e-2, 0.1, 1.0], "dual.lr": [1e-4, 1e-3, 1e-2, 0.1, 1.0]},
    "cbp": {"dual.alpha": [1.0, 2.0, 5.0, 8.0, 15.0, 50.0, 100.0, 300.0, 500.0]},
}


DUAL = gridworld_dual_settings()  # the recipe's YAML: the reference code's timing, lambda_0 and lambda_max


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-threads", type=int, default=1, help="torch threads for the Table-1 runs (default 1)")
    parser.add_argument("--grid-threads", type=int, default=2, help="torch threads for the sweep grid (default 2)")
    parser.add_argument("--iterations", type=int, default=1500)
    parser.add_argument("--skip-grid", action="store_true", help="only the Table-1 runs")
    args = parser.parse_args()
    torch.set_num_threads(args.run_threads)
    model = gridworld_model(0.9)
    run_tabular_sweep(
        model,
        "gda",
        seeds=[1],
        iterations=5,
        progress=False,
        estimator=EstimatorConfig("exact"),
        **DUAL,
    )  # warm-up (LP, lazy imports)
    print(f"T = {args.iterations}, seeds = {SEEDS}")

    print(f"\n# one Table-1 run per algorithm (5 seeds batched; target < 1 s); torch threads: {args.run_threads}")
    for algorithm, per_seed in SEED_SECONDS_PER_RUN.items():
        seconds, _ = timed(
            lambda a=algorithm: run_tabular_sweep(
                model,
                a,
                iterations=args.iterations,
                progress=False,
                seeds=[1, 2, 3, 4, 5],
                estimator=EstimatorConfig("exact"),
                **DUAL,
            )
        )
        seed_total = per_seed * len(SEEDS)
        print(
            f"{algorithm:6s} ours {seconds:6.2f} s   seed {seed_total:6.1f} s   speed-up {seed_total / seconds:7.1f}x"
        )

    if args.skip_grid:
        return
    torch.set_num_threads(args.grid_threads)
    print(
        f"\n# the reference code's model-based sweep grid × 5 seeds (target < 60 s on two cores); "
        f"threads: {args.grid_threads}"
    )
    total = 0.0
    for algorithm, grid in GRIDS.items():
        n_configs = 1
        for values in grid.values():
            n_configs *= len(values)
        seconds, result = timed(
            lambda a=algorithm, g=grid: run_tabular_sweep(
                model,
                a,
                iterations=args.iterations,
                grid=g,
                log_every=10,
                progress=False,
                seeds=[1, 2, 3, 4, 5],
                estimator=EstimatorConfig("exact"),
                **DUAL,
            )
        )
        total += seconds
        print(
            f"{algorithm:6s} {n_configs:4d} configs × {len(SEEDS)} seeds: {seconds:6.2f} s ({len(result.table)} rows)"
        )
    seed_seconds = SEED_GRID_MINUTES * 60
    print(f"grid   ours {total:6.2f} s   seed {seed_seconds:6.0f} s   speed-up {seed_seconds / total:7.1f}x")


if __name__ == "__main__":
    main()
