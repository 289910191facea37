"""Model-free CBP: the reference code's loop, written independently in NumPy, on a chosen random stream (issue #14).

    python benchmarks/bench_cbp_reference.py --stream ours              # our GenerativeSampler's float32 stream
    python benchmarks/bench_cbp_reference.py --stream ours --ours       # ... and our trainer on the same stream
    python benchmarks/bench_cbp_reference.py --stream numpy             # a NumPy RandomState, as np.random.choice

The loop follows the reference source (`CBP_TDSampling.py`, `TD.py`): Q̂ reset every iteration and updated one
SARSA step at a time, COCOB on −(Ĵ_c − b) with Reward kept at 0, KT with max(g̃, 0) where the bet is ≤ 0 and
G_max = (1 + 2U)/(1 − 0.9). Prints OG / CV every 50 iterations (≈ 2 s per iteration at n = 3000).
`tests/estimators/test_td.py` checks it against our trainer on the same stream.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator

import numpy as np
import torch

from reproduction.runs import gridworld_dual_settings
from torchrl_cmdp.envs import gridworld_model
from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.estimators import EstimatorConfig, GenerativeSampler
from torchrl_cmdp.exact import dual_bound, solve_cmdp
from torchrl_cmdp.trainers import run_tabular_sweep

DUAL = gridworld_dual_settings()  # the recipe's YAML: the reference code's timing, lambda_0 and lambda_max


def _our_stream(model: TabularCMDP, seed: int):
    sampler = GenerativeSampler(model, [seed])

    def transitions(pi: np.ndarray, count: int) -> Iterator[tuple[int, int, int, int]]:
        done = 0
        while done < count:  # the chunks our TDEstimator draws
            m = min(50_000, count - done)
            done += m
            td = sampler.sample(torch.from_numpy(pi).unsqueeze(0), m)[0]
            steps = zip(td["observation"], td["action"], td["next", "observation"], td["next", "action"], strict=True)
            yield from (tuple(int(x) for x in step) for step in steps)

    return transitions


def _numpy_stream(model: TabularCMDP, seed: int):
    rng = np.random.RandomState(1000 + seed)
    S, A = model.n_states, model.n_actions
    p_cdf = model.P.numpy().cumsum(-1)

    def transitions(pi: np.ndarray, count: int) -> Iterator[tuple[int, int, int, int]]:
        pi_cdf = pi.cumsum(-1)
        for _ in range(count):  # np.random.choice's draws: randint, then inverse CDF of random_sample()
            s, a = divmod(rng.randint(S * A), A)
            s2 = int(np.searchsorted(p_cdf[s, a] / p_cdf[s, a, -1], rng.random_sample(), side="right"))
            a2 = int(np.searchsorted(pi_cdf[s2] / pi_cdf[s2, -1], rng.random_sample(), side="right"))
            yield s, a, s2, a2

    return transitions


def reference_cbp_model_free(
    model: TabularCMDP, seed: int, n: int, iterations: int, stream: str = "ours", every: int = 0
) -> tuple[list[float], list[float]]:
    """OG_0 … OG_T and CV_0 … CV_T of the reference loop (gridworld γ = 0.9, α = 5) on ``stream``."""
    S, A = model.n_states, model.n_actions
    P, R, G = model.P.numpy(), model.reward.numpy(), model.cost.numpy()[..., 0]
    rho, gamma, b = model.rho.numpy(), model.gamma, 1.5
    lam_max = 2 * float(dual_bound(model)[0])
    g_max = (1 + lam_max) / (1 - 0.9)
    optimum = solve_cmdp(model).value
    transitions = (_our_stream if stream == "ours" else _numpy_stream)(model, seed)
    pi1 = np.random.RandomState(seed).dirichlet(np.ones(A), size=S)
    pi, sum_g, wealth, bet = pi1.copy(), np.zeros((S, A)), np.ones((S, A)), np.ones((S, A))
    L = G_sum = theta = 0.0
    lam, og, cv = 1.0, [], []

    def value(p, x):
        v = np.linalg.solve(np.eye(S) - gamma * np.einsum("sat,sa->st", P, p), (p * x).sum(1))
        return rho @ v

    for t in range(1, iterations + 2):
        og.append(optimum - value(pi, R))
        cv.append(b - value(pi, G))
        if every and (t - 1) % every == 0:
            print(f"iteration {t - 1}: OG {og[-1]:.4f}  CV {cv[-1]:.4f}", flush=True)
        if t == iterations + 1:
            return og, cv
        q = np.zeros((2, S, A))
        for s, a, s2, a2 in transitions(pi, S * A * n):
            q[0, s, a] += 0.01 * (R[s, a] + gamma * q[0, s2, a2] - q[0, s, a])
            q[1, s, a] += 0.01 * (G[s, a] + gamma * q[1, s2, a2] - q[1, s, a])
        g = -(rho @ (pi * q[1]).sum(1) - b)
        L, G_sum, theta = max(L, abs(g)), G_sum + abs(g), theta + g
        lam_t, lam = lam, min(max(1.0 + theta / (L * max(G_sum + L, 5.0 * L)) * L, 0.0), lam_max)
        grad = (q[0] + lam_t * q[1]) / g_max
        g_tilde = grad - (grad * pi).sum(1, keepdims=True)
        g_tilde = np.where(bet <= 0, np.maximum(g_tilde, 0.0), g_tilde)
        sum_g, wealth = sum_g + g_tilde, wealth + g_tilde * bet
        bet = sum_g * wealth / t
        p_hat = pi1 * np.maximum(bet, 0.0)
        norm = p_hat.sum(1, keepdims=True)
        pi = np.where(norm > 0, p_hat / np.where(norm > 0, norm, 1.0), pi1)
    return og, cv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-samples", type=int, default=3000)
    parser.add_argument("--iterations", type=int, default=400)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--stream", choices=("ours", "numpy"), default="ours")
    parser.add_argument("--ours", action="store_true", help="also run our trainer (default blocks) on our stream")
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = gridworld_model(0.9)
    if args.ours:
        estimator = EstimatorConfig(
            name="td", n_samples=args.n_samples, step_size=0.01, chunk_size=50_000, sampler="generative"
        )
        table = run_tabular_sweep(
            model, "cbp", seeds=[args.seed], iterations=args.iterations, hyperparameters={"alpha": 5.0},
            estimator=estimator, progress=False, **DUAL,
        ).table  # fmt: skip
        for i in range(0, args.iterations + 1, 50):
            print(f"ours, iteration {i}: OG {table['og'][i]:.4f}  CV {table['cv'][i]:.4f}", flush=True)
    print(f"# reference loop, {args.stream} stream, n = {args.n_samples}, seed {args.seed}")
    reference_cbp_model_free(model, args.seed, args.n_samples, args.iterations, args.stream, every=50)


if __name__ == "__main__":
    main()
