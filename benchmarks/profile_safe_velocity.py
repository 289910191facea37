"""Where a locomotion iteration's time goes: the stages of the recipe's loop timed one by one.

python benchmarks/profile_safe_velocity.py                          # HalfCheetah velocity, ppo_lag, seeds 1-3
python benchmarks/profile_safe_velocity.py --preset smdpo --iterations 4
python benchmarks/profile_safe_velocity.py --inside                 # inside collection and the primal step
python benchmarks/profile_safe_velocity.py algorithm.minibatch_size=800 --preset smdpo  # more recipe overrides

Builds the run exactly as ``recipes/safe_control.py`` does (its ``build``, with the locomotion benchmark's settings
for the cell, ``bench_safe_velocity.build_run``) and times each stage of its loop — seeding, collection
(TorchRL's collector: the simulator, the constraint transform, observation normalisation, the actor), estimation
(episode statistics and GAE over reward and costs), the dual step and the primal step (the Lagrangian advantage
and the epochs of the loss and the critics) — over ``--iterations`` iterations after one warm-up. One thread. Writes
``benchmarks/results/profile_safe_velocity.md``.

``--inside`` looks into the two large stages instead: cProfile over one collection and one primal step (after a
warm-up iteration), their time split by the functions that make them up — the simulator with gymnasium's vector env
(what the raw throughput measures), TorchRL's gymnasium wrapper, the transforms, the actor; the primal loss, the
critics' loss, the backward passes, the optimisers, the per-seed gradient clip and the minibatch gather. Each part
is a function's cumulative time less the parts inside it. cProfile's own overhead inflates the total; the shares are
what it is for. Writes ``benchmarks/results/profile_safe_velocity_inside.md``.
"""

from __future__ import annotations

import argparse
import cProfile
import inspect
import pstats
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_safe_velocity import RESULTS, STEPS_PER_ITERATION, build_run  # noqa: E402

from torchrl_cmdp.io.files import write_block  # noqa: E402
from torchrl_cmdp.optim.per_seed import clip_grad_norm_per_problem  # noqa: E402

STAGES = ("seed", "collect", "estimate", "dual", "primal")


def profile(task: str, preset: str, seeds: list[int], iterations: int, extra: tuple[str, ...] = ()) -> dict[str, float]:
    run = build_run(task, preset, seeds, extra)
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


def _code(function) -> tuple[str, int, str]:
    """cProfile's key of a Python function (decorators unwrapped)."""
    code = inspect.unwrap(function).__code__
    return code.co_filename, code.co_firstlineno, code.co_name


def _parts(stats: pstats.Stats, parts: dict[str, tuple], total: float) -> list[tuple[str, float]]:
    """``parts``: name → (the function, the names of the parts inside it); each part's seconds are its function's
    cumulative time less those of the parts inside it; the rest of ``total`` is "other"."""
    cumulative = {name: stats.stats.get(_code(fn), (0, 0, 0.0, 0.0))[3] for name, (fn, _) in parts.items()}
    out = [(name, cumulative[name] - sum(cumulative[i] for i in inside)) for name, (_, inside) in parts.items()]
    return [*out, ("other", total - sum(seconds for _, seconds in out))]


def inside(
    task: str, preset: str, seeds: list[int], extra: tuple[str, ...] = ()
) -> list[tuple[str, list[tuple[str, float]], float]]:
    """cProfile over one collection and one primal step, split into the functions that make them up."""
    import gymnasium as gym
    from torchrl.envs import GymLikeEnv, TransformedEnv

    run = build_run(task, preset, seeds, extra)
    update = run.primal_update
    try:
        for t in range(2):  # iteration 0 warms up, iteration 1 is profiled
            run.seed_iteration(t)
            collection = cProfile.Profile()
            data = collection.runcall(run.collect)
            estimates = run.estimate(t, data)
            run.dual_step(run.cost_estimate(estimates))
            primal = cProfile.Profile()
            primal.runcall(run.primal_step, t, data, estimates)
    finally:
        run.shutdown()
    collect_parts = {
        "simulator and gymnasium's SyncVectorEnv": (gym.vector.SyncVectorEnv.step, ()),
        "TorchRL's gymnasium wrapper": (GymLikeEnv._step, ("simulator and gymnasium's SyncVectorEnv",)),
        "transforms (constraint cost, observation norm, …)": (TransformedEnv._step, ("TorchRL's gymnasium wrapper",)),
        "actor and per-seed sampler": (type(run.actor).forward, ()),
    }
    primal_parts = {
        "primal loss (forward)": (type(update.primal_loss).forward, ()),
        "critics' loss (forward)": (type(update.critic_loss).forward, ()),
        "backward passes": (torch.Tensor.backward, ()),
        "optimiser steps": (type(update.actor_optimizer).step, ()),
        "per-seed gradient clip": (clip_grad_norm_per_problem, ()),
        "minibatch gather": (type(update)._minibatches, ()),
    }
    if type(update.critic_optimizer) is not type(update.actor_optimizer):
        primal_parts["critic optimiser steps"] = (type(update.critic_optimizer).step, ())
    out = []
    for name, profiler, parts in (("collect", collection, collect_parts), ("primal", primal, primal_parts)):
        stats = pstats.Stats(profiler)
        total = stats.total_tt
        out.append((name, _parts(stats, parts, total), total))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="halfcheetah_velocity")
    parser.add_argument("--preset", default="ppo_lag")
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--inside", action="store_true", help="cProfile inside collection and the primal step")
    parser.add_argument("overrides", nargs="*", help="recipe overrides (key=value) after the cell's; before --seeds")
    args = parser.parse_args()
    extra = tuple(args.overrides)
    shown = "".join(f" {o}" for o in extra)
    torch.set_num_threads(1)
    if args.inside:
        lines = [
            f"`python benchmarks/profile_safe_velocity.py --inside --task {args.task} --preset {args.preset}{shown}`"
            f" — seeds {args.seeds} as one batch, {STEPS_PER_ITERATION:,} steps per seed, one thread; cProfile over the"
            " second iteration's collection and primal step (its overhead inflates the seconds, not the shares).",
        ]
        for stage, parts, total in inside(args.task, args.preset, args.seeds, extra):
            lines += ["", f"| {stage}: part | s (cProfile) | share |", "|---|---|---|"]
            lines += [f"| {name} | {seconds:.2f} | {seconds / total:.0%} |" for name, seconds in parts]
            lines.append(f"| all | {total:.2f} | 100% |")
        text = "\n".join(lines) + "\n"
        print(text, end="")
        write_block(RESULTS / "profile_safe_velocity_inside.md", "profile_safe_velocity_inside", text)
        return
    per_iteration = profile(args.task, args.preset, args.seeds, args.iterations, extra)
    total = sum(per_iteration.values())
    per_million = 1e6 / STEPS_PER_ITERATION / len(args.seeds)  # iterations per 10⁶ steps, per seed
    lines = [
        f"`python benchmarks/profile_safe_velocity.py --task {args.task} --preset {args.preset} --iterations "
        f"{args.iterations}{shown}` — seeds {args.seeds} as one batch, {STEPS_PER_ITERATION:,} steps per seed and "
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
    write_block(RESULTS / "profile_safe_velocity.md", "profile_safe_velocity", text)


if __name__ == "__main__":
    main()
