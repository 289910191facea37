"""sMDPO's unbounded direction: which bound keeps the per-update KL small, measured (docs/algorithms.md §sMDPO).

python benchmarks/bench_smdpo_bounding.py                       # every variant, seeds 1-3, 25 iterations
python benchmarks/bench_smdpo_bounding.py --task hopper_velocity --iterations 10

Each variant is one run of ``recipes/safe_control.py algorithm=smdpo`` with the locomotion benchmark's settings
(``bench_safe_velocity.py``: minibatches of 100, lr 3e-4, target KL 0.02 checked after each epoch) plus the
variant's overrides, the seeds as one batch, in ``benchmarks/results/smdpo_bounding/<task>/<variant>``; a finished
run is skipped, an unfinished one resumes. The default task is HalfCheetah velocity with the control-effort cost,
where the unclipped surrogate's updates reached a KL of 3.8 at 10⁶ steps (the effort cost's advantages are large,
so ``1 + η·A_L < 0`` on many samples).

Writes ``benchmarks/results/smdpo_bounding.md``: per variant the per-update ``kl_approx`` (median, 95th
percentile, max over seeds and iterations, updates above 0.1 and above 1), the final return and costs (last 5
iterations) and the seconds per seed.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_safe_velocity import ADAM_LOCOMOTION, LOCOMOTION, RESULTS, ROOT, rows_of  # noqa: E402

from torchrl_cmdp.io.files import write_block  # noqa: E402

#: variant → overrides on top of the locomotion settings (the preset's clip_epsilon is 0.2, chosen by this table)
UNBOUNDED = "algorithm.primal.clip_epsilon=null"
VARIANTS = {
    "unbounded": [UNBOUNDED],
    "clip_0.2": ["algorithm.primal.clip_epsilon=0.2"],
    "kl_stop_minibatch": [UNBOUNDED, "algorithm.kl_check=minibatch"],
    "rescale": [UNBOUNDED, "algorithm.lagrangian.rescale=true"],
}


def run(task: str, variant: str, seeds: list[int], iterations: int) -> Path:
    out = RESULTS / "smdpo_bounding" / task / variant
    if len(rows_of(out / "metrics.csv")) >= iterations * len(seeds) and not (out / "checkpoint.pt").is_file():
        return out
    command = [
        sys.executable,
        str(ROOT / "recipes" / "safe_control.py"),
        f"env={task}",
        "algorithm=smdpo",
        f"seeds=[{','.join(map(str, seeds))}]",
        f"iterations={iterations}",
        *LOCOMOTION,
        *ADAM_LOCOMOTION,
        *VARIANTS[variant],
        "resume=true",
        "figure=false",
        "progress=false",
        f"hydra.run.dir={out}",
    ]
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"{task} {variant} failed:\n{proc.stderr[-3000:]}")
    (out / "checkpoint.pt").unlink(missing_ok=True)
    return out


def summary(task: str, variant: str, out: Path, seeds: list[int]) -> str:
    rows = rows_of(out / "metrics.csv")
    kl = sorted(float(r["kl_approx"]) for r in rows)
    last = max(int(r["iteration"]) for r in rows)
    tail = [r for r in rows if int(r["iteration"]) > last - 5]
    costs = [k for k in rows[0] if k.startswith("episode_cost_")]
    final_costs = " / ".join(f"{statistics.mean(float(r[k]) for r in tail):.1f}" for k in costs)
    seconds = sum({int(r["iteration"]): float(r["seconds"]) for r in rows}.values()) / len(seeds)
    return (
        f"| {task} | {variant} | {' '.join(VARIANTS[variant]) or '—'} | {statistics.median(kl):.4f} |"
        f" {kl[int(0.95 * (len(kl) - 1))]:.3f} | {kl[-1]:.3f} | {sum(k > 0.1 for k in kl)} |"
        f" {sum(k > 1 for k in kl)} | {statistics.mean(float(r['episode_return']) for r in tail):.0f} |"
        f" {final_costs} | {seconds:.0f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="halfcheetah_velocity_effort")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--iterations", type=int, default=25)
    args = parser.parse_args()
    lines = [
        f"`python benchmarks/bench_smdpo_bounding.py --task {args.task} --iterations {args.iterations}` — sMDPO "
        f"(η = 0.3, ratio estimator) with the locomotion settings, seeds {args.seeds} as one batch, "
        f"{args.iterations} iterations of 8 envs × 1000 steps; kl_approx per seed and update; final = last 5 "
        "iterations.",
        "",
        "| task | variant | overrides | kl median | kl p95 | kl max | updates > 0.1 | updates > 1 | final return |"
        " final costs | s per seed |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for variant in args.variants:
        out = run(args.task, variant, args.seeds, args.iterations)
        lines.append(summary(args.task, variant, out, args.seeds))
        print(lines[-1], flush=True)
    write_block(RESULTS / "smdpo_bounding.md", "smdpo_bounding", "\n".join(lines))


if __name__ == "__main__":
    main()
