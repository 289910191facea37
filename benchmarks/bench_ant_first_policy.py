"""What Ant's reward pays a first policy of spread σ (docs/neural.md §envs, Ant):

Ant-v4 (Safety-Gymnasium's ``SafetyAntVelocity-v1`` reward, unchanged) pays ``1`` per healthy step plus the x
velocity and charges ``0.5 ‖a‖²`` on the action the policy sent, before MuJoCo clamps it to ``[-1, 1]``. Zero-mean
Gaussian actions of spread σ cost ``0.5 · 8 · σ²`` per step on average, so σ = 1 (OmniSafe's ``log σ = 0``, our
default ``network.init_std``) is paid about −3 per step, and the episode ends when the torso leaves ``z ∈ [0.2, 1]``.
With a negative reward per step a policy earns more the sooner its episode ends. For each σ this prints the
episodes' mean length, the reward per step, the control charge per step and how the episodes ended.

    python benchmarks/bench_ant_first_policy.py                  # σ = 1, 0.5, 0.25; 5000 steps each
    python benchmarks/bench_ant_first_policy.py --stds 1 0.7 --steps 20000

Writes ``benchmarks/results/ant_first_policy.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

from torchrl_cmdp.io.files import write_block

RESULTS = Path(__file__).parent / "results" / "ant_first_policy.md"


def roll(std: float, steps: int, seed: int) -> dict[str, float]:
    """``steps`` steps of ``a ~ N(0, σ² I)`` on Ant-v4, resetting at each episode's end."""
    env = gym.make("Ant-v4")
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    lengths, rewards, charges, too_high = [], [], [], 0
    length = 0
    for _ in range(steps):
        _, reward, terminated, truncated, info = env.step(rng.normal(0.0, std, env.action_space.shape))
        rewards.append(reward)
        charges.append(-info["reward_ctrl"])
        length += 1
        if terminated or truncated:
            too_high += int(terminated and env.unwrapped.data.qpos[2] > 1.0)
            lengths.append(length)
            length = 0
            env.reset()
    env.close()
    return {
        "episodes": len(lengths),
        "mean length": float(np.mean(lengths)) if lengths else float(steps),
        "reward per step": float(np.mean(rewards)),
        "control charge per step": float(np.mean(charges)),
        "ended with z > 1": too_high,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stds", type=float, nargs="+", default=[1.0, 0.5, 0.25])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.steps <= 0:
        parser.error(f"--steps must be > 0, got {args.steps}.")
    if not all(std > 0 for std in args.stds):
        parser.error(f"--stds must all be > 0, got {args.stds}.")
    rows = {std: roll(std, args.steps, args.seed) for std in args.stds}
    columns = list(next(iter(rows.values())))
    lines = [
        f"`python benchmarks/bench_ant_first_policy.py --stds {' '.join(map(str, args.stds))} --steps {args.steps}"
        f" --seed {args.seed}` — Ant-v4, actions N(0, σ²) as the env receives them (unclipped).",
        "",
        "| σ | " + " | ".join(columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for std, row in rows.items():
        cells = [f"{v:.2f}" if isinstance(v, float) else str(v) for v in row.values()]
        lines.append(f"| {std} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    print(text)
    write_block(RESULTS, RESULTS.stem, text)


if __name__ == "__main__":
    main()
