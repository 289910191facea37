"""Observation normalisation refreshed between iterations (docs/neural.md §envs)."""

from __future__ import annotations

import torch
from torchrl.envs import ObservationNorm


class RunningObservationNorm(ObservationNorm):
    """TorchRL's ``ObservationNorm`` (``(x − loc) / scale``, standard-normal form) whose ``loc``/``scale`` are the
    running mean and standard deviation of every observation seen so far, refreshed by :meth:`update_` once per
    collected batch instead of at every step (TorchRL's ``VecNorm`` updates per step, which costs ≈ 1 ms per call
    here). The statistics are buffers: they are in the env's ``state_dict`` (exact resume).

    Args:
        size: the observation dimension ``D`` (the statistics are ``[D]``, pooled over every batch dim).
        in_key: the observation key.
        eps: floor of ``scale``.
    """

    def __init__(self, size: int, in_key: str = "observation", eps: float = 1e-4) -> None:
        super().__init__(loc=torch.zeros(size), scale=torch.ones(size), in_keys=[in_key], standard_normal=True)
        self.min_scale = float(eps)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("sum_squares", torch.zeros(size, dtype=torch.float64))

    @torch.no_grad()
    def update_(self, normalized: torch.Tensor) -> None:
        """Fold a batch of observations, as written by this transform (normalised with the current
        statistics), into the running statistics (Chan et al.'s parallel update) and refresh ``loc``/``scale``."""
        raw = (normalized.to(torch.float64) * self.scale.to(torch.float64) + self.loc.to(torch.float64)).reshape(
            -1, self.mean.shape[-1]
        )
        n = raw.shape[0]
        batch_mean = raw.mean(0)
        batch_ss = ((raw - batch_mean) ** 2).sum(0)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean += delta * n / total
        self.sum_squares += batch_ss + delta**2 * self.count * n / total
        self.count = total
        self.loc.copy_(self.mean.to(self.loc))
        self.scale.copy_((self.sum_squares / total).sqrt().clamp_min(self.min_scale).to(self.scale))
