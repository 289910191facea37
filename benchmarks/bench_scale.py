"""Scale-out on this machine: the model-based sweep through joblib vs Ray, and collector workers on MuJoCo.

python benchmarks/bench_scale.py                 # both parts (needs pip install -e ".[ray]")
python benchmarks/bench_scale.py --skip-sweep    # only the collectors

1. ``python recipes/gridworld.py +sweep=model_based`` (9 jobs: 3 algorithms × 3 γ, each its whole seed grid ×
   5 seeds × T = 1500 as one batch) through ``hydra/launcher=joblib`` and ``hydra/launcher=ray_cluster`` on a local
   Ray cluster started beforehand (``ray start --head`` on 127.0.0.1, 2 CPUs) — its start-up timed apart.
2. Collector frames/s on HalfCheetah velocity (16 envs per iteration step, random-init Gaussian actor):
   ``collector.kind=single`` vs ``multi`` with 2 workers (8 envs each), as the trainer builds them.

Writes ``benchmarks/results/scale.md``.
"""

from __future__ import annotations

import argparse
import functools
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from torchrl_cmdp.io.files import write_block

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _sweep(launcher: list[str], out: Path) -> float:
    start = time.perf_counter()
    cmd = [
        sys.executable,
        str(ROOT / "recipes" / "gridworld.py"),
        "+sweep=model_based",
        "progress=false",
        f"hydra.sweep.dir={out}",
        *launcher,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    if proc.returncode:
        raise SystemExit(proc.stderr[-3000:])
    return time.perf_counter() - start


def sweeps() -> list[str]:
    from reproduction.launchers import local_ray_cluster

    with tempfile.TemporaryDirectory() as tmp:
        joblib = _sweep(["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"], Path(tmp) / "joblib")
        start = time.perf_counter()
        with local_ray_cluster(num_cpus=2) as address:
            startup = time.perf_counter() - start
            on_ray = ["hydra/launcher=ray_cluster", f"hydra.launcher.ray.init.address={address}"]
            ray_seconds = _sweep(on_ray, Path(tmp) / "ray")
            rerun = _sweep(on_ray, Path(tmp) / "ray")
    return [
        f"- `+sweep=model_based` (9 jobs), 2 cores: joblib (2 processes) **{joblib:.0f} s**; Ray cluster "
        f"(2 CPUs) **{ray_seconds:.0f} s** plus {startup:.0f} s to start the cluster (`ray start --head`); the "
        f"re-run on Ray with every job complete (all skipped) {rerun:.0f} s."
    ]


def collectors(steps: int = 3) -> list[str]:
    import torch

    from torchrl_cmdp.envs.safe import make_velocity_task
    from torchrl_cmdp.modules.networks import make_actor
    from torchrl_cmdp.trainers.collectors import make_collector

    torch.set_num_threads(1)
    lines = []
    rates = {}
    for kind, workers in (("single", 1), ("multi", 2)):
        maker = functools.partial(
            make_velocity_task,
            problems=None,
            task="halfcheetah",
            envs_per_seed=16 // workers,
            budgets=[25.0],
            normalize_observations=False,
        )
        env = maker()
        actor = make_actor(
            env.observation_spec["observation"].shape[-1],
            env.action_spec,
            num_cells=[64, 64],
            activation="tanh",
            distribution="normal",
        )
        collector = make_collector(
            kind, env if kind == "single" else maker, actor, frames_per_batch=16 * 1000, workers=workers
        )
        collector.next()  # start-up and warm-up
        start = time.perf_counter()
        for _ in range(steps):
            collector.next()
            collector.update_policy_weights_()
        rates[kind] = 16 * 1000 * steps / (time.perf_counter() - start)
        collector.shutdown()
    lines.append(
        f"- collector on HalfCheetah velocity (16 envs, 1000 steps per batch, Gaussian MLP actor, weights pushed "
        f"after each batch): single {rates['single']:,.0f} frames/s; `collector.kind=multi collector.workers=2` "
        f"{rates['multi']:,.0f} frames/s (**{rates['multi'] / rates['single']:.2f}×**)."
    )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-sweep", action="store_true")
    parser.add_argument("--skip-collectors", action="store_true")
    args = parser.parse_args()
    lines = [f"`python benchmarks/bench_scale.py` ({time.strftime('%Y-%m-%d')}, this 2-core machine):", ""]
    if not args.skip_sweep:
        lines += sweeps()
    if not args.skip_collectors:
        lines += collectors()
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_block(RESULTS / "scale.md", "scale", text)


if __name__ == "__main__":
    main()
