"""Compiled (Numba) loops of the model-free estimator: inverse-CDF draws, blocked TD(0) (docs/reference.md §3).

These are the only loops in the package that are not tensor operations. The TD recursion is sequential (each
block reads the ``Q̂`` the previous block wrote), so as tensor operations it costs a handful of small kernel
launches per block; here one call runs a whole chunk, and the generative sampler's draws are decoded inside
the same pass, sample by sample, without materialising the transitions.

Every function takes NumPy views of the tensors (``tensor.numpy()``, no copy) and writes in place. A categorical
table is the tuple ``(support, cdf, width)`` of :class:`~torchrl_cmdp.estimators.samplers.InverseCDFTable`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["decode_generative", "draw_columns", "generative_td_blocks", "td_blocks"]


@njit(cache=True, inline="always")
def _draw(table, row: int, u: float) -> int:
    """The column of ``row`` whose CDF interval holds ``u``: ``support[row, #{k : u ≥ cdf[row, k]}]``."""
    support, cdf, width = table
    j = 0
    for k in range(width - 1):
        j += u >= cdf[row, k]  # branch-free: the comparisons of random draws are unpredictable
    return support[row * width + j]


@njit(cache=True)
def draw_columns(table, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Inverse-CDF draws for flat ``rows[M]`` given ``u[M]`` (float32 draws compared in float64)."""
    out = np.empty(rows.shape[0], dtype=np.int64)
    for m in range(rows.shape[0]):
        out[m] = _draw(table, rows[m], np.float64(u[m]))
    return out


@njit(cache=True, inline="always")
def _decode(u: np.ndarray, g: int, b: int, t: int, n_states: int, n_actions: int, transitions, policy):
    """Sample ``t`` of entry ``b`` from its draws ``u[g]``: the pair ``(s, a) = ⌊u₀·|S||A|⌋``, ``s' ~ P(·|s, a)``
    by ``u₁`` and ``a' ~ π_b(·|s')`` by ``u₂``; returns ``(s·|A| + a, s'·|A| + a')``."""
    n_pairs = n_states * n_actions
    pair = min(np.int64(u[g, 0, t] * np.float32(n_pairs)), n_pairs - 1)  # a float32 product, as torch computes it
    next_state = _draw(transitions, pair, np.float64(u[g, 1, t]))
    next_action = _draw(policy, b * n_states + next_state, np.float64(u[g, 2, t]))
    return pair, next_state * n_actions + next_action


@njit(cache=True)
def decode_generative(u: np.ndarray, n_states: int, n_actions: int, transitions, policy):
    """The generative sampler's transitions from its draws ``u[B, 3, n]``: ``s·|A|+a`` and ``s'·|A|+a'``, ``[B, n]``."""
    B, n = u.shape[0], u.shape[2]
    pair = np.empty((B, n), dtype=np.int64)
    nxt = np.empty((B, n), dtype=np.int64)
    for b in range(B):
        for t in range(n):
            pair[b, t], nxt[b, t] = _decode(u, b, b, t, n_states, n_actions, transitions, policy)
    return pair, nxt


@njit(cache=True, inline="always")
def _apply_block(q, b, index, nxt, signal, signal_rows, alive, size, alpha, alpha_gamma, delta):
    """One block of ``size`` samples of entry ``b``: every ``α·δ`` from the ``Q̂`` before it, then added in sample
    order; sample ``t``'s signals are ``signal[signal_rows[t]]``. (Signal-major loops: the same sums, faster.)"""
    for k in range(q.shape[2]):
        for t in range(size):
            x = signal[signal_rows[t], k]
            delta[k, t] = (alpha * x + alpha_gamma * alive[t] * q[b, nxt[t], k]) - alpha * q[b, index[t], k]
        for t in range(size):
            q[b, index[t], k] += delta[k, t]


@njit(cache=True, nogil=True)
def td_blocks(q, index, nxt, signal, alive, block, alpha, alpha_gamma):
    """Blocked TD(0) over given transitions: ``Q̂_b[s,a] += α[x + γ(1−term)Q̂_b[s',a'] − Q̂_b[s,a]]``.

    ``q[B, |S||A|, 1+K]``; ``index, nxt[B, n]`` (``s·|A|+a`` and ``s'·|A|+a'``); ``signal[B, n, 1+K]``;
    ``alive[B, n]`` (``1 − terminated``). Blocks of ``block`` consecutive samples per entry, from sample 0.
    """
    B, n = index.shape
    delta = np.empty((q.shape[2], block))
    positions = np.arange(n)
    for b in range(B):
        for start in range(0, n, block):
            stop = min(start + block, n)
            rows = slice(start, stop)
            _apply_block(q, b, index[b, rows], nxt[b, rows], signal[b], positions[rows], alive[b, rows], stop - start,
                         alpha, alpha_gamma, delta)  # fmt: skip


@njit(cache=True, nogil=True)
def generative_td_blocks(q, u, first, signals, n_states, n_actions, transitions, policy, block, alpha, alpha_gamma):
    """:func:`td_blocks` on the generative sampler's draws, decoded block by block (the same numbers).

    ``u[G, 3, n]`` are the draws of entries ``first, …, first + G − 1`` (their rows of ``q`` and of ``policy``);
    ``signals[|S||A|, 1+K]`` holds ``(r, c_1, …, c_K)`` per pair; no transition terminates.
    """
    G, n = u.shape[0], u.shape[2]
    delta = np.empty((q.shape[2], block))
    index = np.empty(block, dtype=np.int64)
    nxt = np.empty(block, dtype=np.int64)
    alive = np.ones(block)
    for g in range(G):
        b = first + g
        for start in range(0, n, block):
            size = min(start + block, n) - start
            for t in range(size):
                index[t], nxt[t] = _decode(u, g, b, start + t, n_states, n_actions, transitions, policy)
            _apply_block(q, b, index, nxt, signals, index, alive, size, alpha, alpha_gamma, delta)
