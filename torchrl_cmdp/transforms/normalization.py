"""Observation normalisation refreshed between iterations (docs/neural.md §envs)."""

from __future__ import annotations

import warnings

import torch
from torchrl.envs import ObservationNorm


class RunningObservationNorm(ObservationNorm):
    """TorchRL's ``ObservationNorm`` (``(x − loc) / scale``, standard-normal form) whose ``loc``/``scale`` are the
    running mean and standard deviation of every observation seen so far, refreshed by :meth:`update_` once per
    collected batch instead of at every step (TorchRL's ``VecNorm`` updates per step, which costs ≈ 1 ms per call
    here). The statistics are buffers: they are in the env's ``state_dict`` (exact resume).

    Args:
        size: the observation dimension ``D``.
        in_key: the observation key.
        eps: floor of ``scale``.
        problem_shape: ``P``, the leading batch dims of independent problems (seeds): one set of statistics
            ``[*P, D]`` per problem, pooled over the problem's envs and steps (``()``: one set pooled over every
            batch dim), so that a seed's normalisation never depends on the other seeds of the batch.
        warn_after: steps normalised without any :meth:`update_` after which a warning says the statistics are still
            ``loc 0 / scale 1`` (a loop of one's own that never refreshes them; the recipes' trainer does).
    """

    #: the statistics are refreshed by the loop, not by the transform: count the steps until the first refresh
    _unrefreshed_steps = 0

    def __init__(
        self,
        size: int,
        in_key: str = "observation",
        eps: float = 1e-4,
        problem_shape: tuple[int, ...] = (),
        warn_after: int = 10_000,
    ) -> None:
        self.problem_shape = tuple(problem_shape)
        stats = (*self.problem_shape, 1, size) if self.problem_shape else (size,)  # broadcast over [*P, N, D]
        super().__init__(loc=torch.zeros(stats), scale=torch.ones(stats), in_keys=[in_key], standard_normal=True)
        self.min_scale = float(eps)
        self.register_buffer("count", torch.zeros(self.problem_shape, dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(*self.problem_shape, size, dtype=torch.float64))
        self.register_buffer("sum_squares", torch.zeros(*self.problem_shape, size, dtype=torch.float64))
        self.warn_after = int(warn_after)

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        if self._unrefreshed_steps >= 0:
            if bool(self.count.any()):  # statistics loaded (a resumed run): nothing to watch
                self._unrefreshed_steps = -1
                return super()._apply_transform(obs)
            self._unrefreshed_steps += 1
            if self._unrefreshed_steps == self.warn_after:
                warnings.warn(
                    f"RunningObservationNorm has normalised {self.warn_after} steps without a refresh: its statistics "
                    "are still loc 0 / scale 1. Call transform.update_(batch['observation']) after each collected "
                    "batch (OnPolicyPrimalDual.collect does; docs/neural.md §envs).",
                    stacklevel=2,
                )
                self._unrefreshed_steps = -1  # once
        return super()._apply_transform(obs)

    @torch.no_grad()
    def update_(self, normalized: torch.Tensor) -> None:
        """Fold a batch of observations, as written by this transform (normalised with the current
        statistics), into the running statistics (Chan et al.'s parallel update) and refresh ``loc``/``scale``."""
        P, D = self.problem_shape, self.mean.shape[-1]
        if P:  # [*P, N, T, D] with the statistics [*P, 1, D]: put them beside every sample
            lead = normalized.shape[len(P) : -1]
            loc, scale = (x.reshape(*P, *([1] * len(lead)), D) for x in (self.loc, self.scale))
        else:
            loc, scale = self.loc, self.scale
        raw = (normalized.to(torch.float64) * scale.to(torch.float64) + loc.to(torch.float64)).reshape(*P, -1, D)
        n = raw.shape[-2]
        batch_mean = raw.mean(-2)
        batch_ss = ((raw - batch_mean.unsqueeze(-2)) ** 2).sum(-2)
        total = self.count + n
        count, total_ = self.count.unsqueeze(-1), total.unsqueeze(-1)
        delta = batch_mean - self.mean
        self.mean += delta * n / total_
        self.sum_squares += batch_ss + delta**2 * count * n / total_
        self.count = total
        self._unrefreshed_steps = -1
        self.loc.copy_(self.mean.reshape(self.loc.shape).to(self.loc))
        variance = self.sum_squares / total_
        self.scale.copy_(variance.sqrt().clamp_min(self.min_scale).reshape(self.scale.shape).to(self.scale))
