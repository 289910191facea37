"""Where a locomotion iteration's time goes: the stages of the recipe's loop timed one by one.

python benchmarks/profile_safe_velocity.py                          # HalfCheetah velocity, ppo_lag, seeds 1-3
python benchmarks/profile_safe_velocity.py --preset smdpo --iterations 4

Builds the run exactly as ``recipes/safe_control.py`` does (its ``build``, with the locomotion benchmark's settings
for the preset, ``bench_safe_velocity.locomotion_settings``) and times each stage of its loop — seeding, collection
(TorchRL's collector: the simulator, the constraint transform, observation normalisation, the actor), estimation
(episode statistics and GAE over reward and costs), the dual step and the primal step (the Lagrangian advantage
and the epochs of the loss and the critics) — over ``--iterations`` iterations after one warm-up. One thread. Writes
``benchmarks/results/profile_safe_velocity.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_safe_velocity import STEPS_PER_ITERATION, locomotion_settings  # noqa: E402

STAGES = ("seed", "collect", "estimate", "dual", "primal")


def profile(task: str, preset: str, seeds: list[int], iterations: int) -> dict[str, float]:
    from hydra import compose, initialize_config_dir
    from safe_control import build

    overrides = [f"env={task}", f"algorithm={preset}", f"seeds=[{','.join(map(str, seeds))}]"]
    overrides += locomotion_settings(preset)
    with initialize_config_dir(str(ROOT / "recipes" / "config" / "safe_control"), version_base=None):
        cfg = compose("safe_control", overrides=overrides)
    run, timing = build(cfg)
    spent = dict.fromkeys(STAGES, 0.0)
    try:
        for t in range(iterations + 1):  # iteration 0 warms up
            marks = [time.perf_counter()]
            run.seed_iteration(t)
            marks.append(time.perf_counter())
            data = run.collect()
            marks.append(time.perf_counter())
            estimates = run.estimate(t, data)
            marks.append(time.perf_counter())
            run.dual_step(run.cost_estimate(estimates))
            marks.append(time.perf_counter())
            run.primal_step(t, data, estimates)
            marks.append(time.perf_counter())
            if t:
                for stage, start, end in zip(STAGES, marks[:-1], marks[1:], strict=True):
                    spent[stage] += end - start
    finally:
        run.shutdown()
    return {stage: seconds / iterations for stage, seconds in spent.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="halfcheetah_velocity")
    parser.add_argument("--preset", default="ppo_lag")
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--iterations", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    per_iteration = profile(args.task, args.preset, args.seeds, args.iterations)
    total = sum(per_iteration.values())
    per_million = 1e6 / STEPS_PER_ITERATION / len(args.seeds)  # iterations per 10⁶ steps, per seed
    lines = [
        f"`python benchmarks/profile_safe_velocity.py --task {args.task} --preset {args.preset} --iterations "
        f"{args.iterations}` — seeds {args.seeds} as one batch, {STEPS_PER_ITERATION:,} steps per seed and "
        f"iteration, one thread, mean over {args.iterations} iterations after a warm-up.",
        "",
        "| stage | s per iteration | share | s per 10⁶ steps per seed |",
        "|---|---|---|---|",
        *(
            f"| {stage} | {seconds:.2f} | {seconds / total:.0%} | {seconds * per_million:.0f} |"
            for stage, seconds in per_iteration.items()
        ),
        f"| all | {total:.2f} | 100% | {total * per_million:.0f} |",
    ]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    (ROOT / "benchmarks" / "results" / "profile_safe_velocity.md").write_text(text)


if __name__ == "__main__":
    main()
