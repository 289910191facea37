"""envpool as a backend for the velocity tasks? (issue #42) Raw stepping of the same 24 HalfCheetah-v4 envs (3 seeds
× 8, the table's cells), one thread, envpool 1.2.5's C++ pool against gymnasium's SyncVectorEnv, alternated in one
process; and envpool's dynamics against gymnasium's -v4 for the same actions from the same noiseless start.

envpool is not a dependency: run it from an environment that has it, e.g.
    python -m venv --system-site-packages /tmp/envpool && /tmp/envpool/bin/pip install envpool==1.2.5
    OMP_NUM_THREADS=1 /tmp/envpool/bin/python benchmarks/bench_envpool.py     # → benchmarks/results/envpool.md
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from torchrl_cmdp.io.files import write_block  # noqa: E402

ENVS, STEPS, ROUNDS = 24, 300, 5


def seconds_per_million(step, action: np.ndarray) -> float:
    tic = time.perf_counter()
    for _ in range(STEPS):
        step(action)
    return (time.perf_counter() - tic) / (STEPS * ENVS) * 1e6


def speed(envpool) -> tuple[list[float], list[float]]:
    pool = envpool.make("HalfCheetah-v4", env_type="gymnasium", num_envs=ENVS, seed=1, num_threads=1)
    vector = gym.vector.SyncVectorEnv([lambda: gym.make("HalfCheetah-v4") for _ in range(ENVS)])
    pool.reset(), vector.reset(seed=1)
    zeros = np.zeros((ENVS, 6))
    ours, theirs = [], []
    for _ in range(ROUNDS):  # alternated: the machine's drift falls on both
        ours.append(seconds_per_million(vector.step, zeros))
        theirs.append(seconds_per_million(pool.step, zeros))
    return ours, theirs


def dynamics(envpool) -> list[tuple[int, float, float, float]]:
    """Per horizon: the largest |Δ observation|, |Δ x_velocity| and |Δ reward| so far, one env, uniform random
    actions (seed 0), both started without reset noise."""
    pool = envpool.make("HalfCheetah-v4", env_type="gymnasium", num_envs=1, seed=1, reset_noise_scale=0.0)
    env = gym.make("HalfCheetah-v4", reset_noise_scale=0.0)
    pool.reset(), env.reset(seed=1)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (1000, 6))
    worst, rows = np.zeros(3), []
    for t, action in enumerate(actions):
        o1, r1, _, _, i1 = pool.step(action[None])
        o2, r2, _, _, i2 = env.step(action)
        worst = np.maximum(
            worst, [np.abs(o1[0] - o2).max(), abs(i1["x_velocity"][0] - i2["x_velocity"]), abs(r1[0] - r2)]
        )
        if t + 1 in (1, 10, 100, 1000):
            rows.append((t + 1, *worst))
    return rows


def main() -> None:
    try:
        import envpool
    except ImportError:
        sys.exit("envpool is not installed here: see this script's docstring.")
    ours, theirs = speed(envpool)
    a, b = statistics.median(ours), statistics.median(theirs)
    lines = [
        "`OMP_NUM_THREADS=1 python benchmarks/bench_envpool.py` (envpool 1.2.5, one thread; 24 HalfCheetah-v4 envs, "
        f"{STEPS} zero-action steps, {ROUNDS} alternated rounds, medians; other jobs may share the machine):",
        "",
        "| backend | s per 10⁶ steps | × gymnasium |",
        "|---|---|---|",
        f"| gymnasium SyncVectorEnv | {a:.1f} | 1.00 |",
        f"| envpool (num_threads=1) | {b:.1f} | {b / a:.2f} |",
        "",
        "Dynamics, same uniform random actions from the same noiseless start (one env), the largest difference so far:",
        "",
        "| steps | observation | x_velocity | reward |",
        "|---|---|---|---|",
        *(f"| {t} | {o:.1e} | {v:.1e} | {r:.1e} |" for t, o, v, r in dynamics(envpool)),
    ]
    text = "\n".join(lines)
    print(text)
    write_block(ROOT / "benchmarks" / "results" / "envpool.md", "envpool", text)


if __name__ == "__main__":
    main()
