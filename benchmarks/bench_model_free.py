"""Wall time of the model-free gridworld runs and the samplers' throughput (issue #3 targets).

    python benchmarks/bench_model_free.py                         # n = 3000, T = 1500, 5 seeds, all 3 algorithms
    python benchmarks/bench_model_free.py --iterations 100        # a quicker estimate (time scales with T)

The reference code's TD loop takes ≈3.3 s per iteration at n = 1000 on one core (docs/reference.md §7), i.e. ≈10 s at
n = 3000.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from tensordict import TensorDict

from reproduction.runs import gridworld_dual_settings
from torchrl_cmdp.envs import GridWorldCMDP, gridworld_model
from torchrl_cmdp.estimators import CollectorSampler, EstimatorConfig, GenerativeSampler, TDEstimator, kernels
from torchrl_cmdp.modules import TabularSoftmaxPolicy
from torchrl_cmdp.trainers import run_tabular_sweep

SEED_SECONDS_PER_ITERATION_PER_1000 = 3.3


DUAL = gridworld_dual_settings()  # the recipe's YAML: the reference code's timing, lambda_0 and lambda_max


def throughput(sampler, probs, n: int, repeats: int = 3) -> float:
    sampler.sample(probs, n)  # warm-up (collector start-up)
    start = time.perf_counter()
    for _ in range(repeats):
        sampler.sample(probs, n)
    return repeats * probs.shape[0] * n / (time.perf_counter() - start)


def profile_td_call(model, n_samples: int, seeds: list[int], workers: int | None, repeats: int = 10) -> None:
    """Where one TD call's time goes (medians of ``repeats``): the draws and the compiled pass, each run serially
    over all seeds, against the whole call with the configured threads (which split the seeds)."""
    probs = torch.softmax(torch.randn(len(seeds), 25, 4, generator=torch.Generator().manual_seed(0)), -1).double()
    sampler = GenerativeSampler(model, seeds)
    estimator = TDEstimator(model, sampler, n_samples, workers=workers)
    policies = TensorDict(probs=probs, batch_size=probs.shape[:1])
    estimator(policies)  # compiles (or loads the cached compiled loops)
    n = estimator.n_updates
    u = sampler.draw(n).numpy()
    q = np.zeros((len(seeds), 100, 2))
    tables = (sampler.signals.numpy(), 25, 4, sampler.transitions.arrays, sampler.policy_table(probs).arrays)

    def median(fn) -> float:
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
        return statistics.median(times)

    call = median(lambda: estimator(policies))
    draws = median(lambda: sampler.draw(n))
    compiled = median(lambda: kernels.generative_td_blocks(q, u, 0, *tables, estimator.block_size, 0.01, 0.009))
    print(
        f"one TD call ({len(seeds)} seeds x {n} updates): {call * 1e3:.1f} ms with "
        f"{workers or torch.get_num_threads()} TD thread(s); serially, the draws (torch.rand) take "
        f"{draws * 1e3:.1f} ms and the compiled decode + TD pass {compiled * 1e3:.1f} ms"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n-samples", type=int, default=3000)
    parser.add_argument("--iterations", type=int, default=1500)
    parser.add_argument("--threads", type=int, default=1, help="torch's intra-op threads")
    parser.add_argument("--workers", type=int, default=None, help="TD threads (default: torch's thread count)")
    parser.add_argument("--algorithms", nargs="+", default=["smdpo", "gda", "cbp"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = gridworld_model(0.9)
    seeds = [1, 2, 3, 4, 5]
    seed_per_iteration = SEED_SECONDS_PER_ITERATION_PER_1000 * args.n_samples / 1000
    workers = args.workers or args.threads
    print(f"n = {args.n_samples}, T = {args.iterations}, seeds = {seeds}, threads: torch {args.threads}, TD {workers}")
    print("\n# profile")
    profile_td_call(model, args.n_samples, seeds, args.workers)
    print("\n# one model-free run per algorithm, 5 seeds batched (target < 60 s for T = 1500, issue #15)")
    estimator = EstimatorConfig(
        "td", n_samples=args.n_samples, workers=args.workers, step_size=0.01, chunk_size=50_000, sampler="generative"
    )
    for algorithm in args.algorithms:
        start = time.perf_counter()
        run_tabular_sweep(
            model,
            algorithm,
            seeds=seeds,
            iterations=args.iterations,
            estimator=estimator,
            progress=False,
            **DUAL,
        )
        seconds = time.perf_counter() - start
        seed_seconds = seed_per_iteration * args.iterations * len(seeds)
        print(
            f"{algorithm:6s} ours {seconds:7.1f} s   seed {seed_seconds:8.0f} s (5 seeds, one core each)   "
            f"speed-up per seed {seed_seconds / seconds:6.0f}x"
        )

    print("\n# sampler throughput (transitions per second)")
    for batch in (5, 1024):
        probs = torch.full((batch, 25, 4), 0.25, dtype=torch.float64)
        generative = throughput(GenerativeSampler(model, range(batch)), probs, 50_000 if batch == 5 else 1000)
        env = GridWorldCMDP(batch_size=(batch,), seed=0, dtype=torch.float64)
        collector = CollectorSampler(env, TabularSoftmaxPolicy.uniform((batch,), 25, 4))
        on_policy = throughput(collector, probs, 1000 if batch == 5 else 100)
        collector.shutdown()
        print(
            f"batch {batch:5d}: generative {generative / 1e6:7.2f} M/s   on-policy collector {on_policy / 1e3:8.1f} k/s"
        )


if __name__ == "__main__":
    main()
