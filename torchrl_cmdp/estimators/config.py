"""Choosing an estimator by name: ``exact`` (model-based) or ``td`` (model-free, docs/reference.md §3)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from torchrl_cmdp.envs.tabular import TabularCMDP, TabularCMDPEnv
from torchrl_cmdp.estimators.exact import ExactEstimator, TabularEstimator
from torchrl_cmdp.estimators.samplers import CollectorSampler, GenerativeSampler
from torchrl_cmdp.estimators.td import TDEstimator
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.utils import as_hyperparameter, check_count

ESTIMATORS = ("exact", "td")
SAMPLERS = ("generative", "collector")


@dataclass(frozen=True)
class EstimatorConfig:
    """How the updates see ``Q`` and ``J``; validated on construction, built per batch with :meth:`build`.

    Args:
        name: ``"exact"`` (the model's values) or ``"td"`` (TD(0)/SARSA from samples, :class:`TDEstimator`).
        n_samples, step_size, chunk_size, sampler: required for ``"td"`` (the recipe's YAML holds their values).
        n_samples: TD updates per state-action pair on average, ``n`` (the reference code: 1000, 2000, 3000).
        step_size: the TD step ``α`` in (0, 1] (the reference code: 0.01).
        block_size: TD updates applied together per batch entry (``None``: ``2|S||A|``).
        chunk_size: transitions per batch entry drawn at once (bounds memory).
        workers: threads the TD estimator splits the batch entries among (``None``: torch's thread count).
        sampler: ``"generative"`` (uniform ``(s, a)``, the reference code) or ``"collector"`` (on-policy, TorchRL
        collector).
    """

    name: str
    n_samples: int | None = None
    step_size: float | None = None
    block_size: int | None = None
    chunk_size: int | None = None
    sampler: str | None = None
    workers: int | None = None

    def __post_init__(self) -> None:
        if self.name not in ESTIMATORS:
            raise ValueError(f"unknown estimator {self.name!r}; choose one of {list(ESTIMATORS)}.")
        if self.is_exact:
            return
        missing = [n for n in ("n_samples", "step_size", "chunk_size", "sampler") if getattr(self, n) is None]
        if missing:  # their values live in the recipe's YAML (recipes/config/gridworld/estimator/td.yaml)
            raise ValueError(f"estimator 'td' needs {', '.join(missing)}.")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; choose one of {list(SAMPLERS)}.")
        optional = tuple(n for n in ("block_size", "workers") if getattr(self, n) is not None)
        for name in ("n_samples", "chunk_size", *optional):
            check_count(getattr(self, name), name)
        as_hyperparameter(self.step_size, "step_size (TD alpha)", high=1.0, high_inclusive=True)

    @property
    def is_exact(self) -> bool:
        return self.name == "exact"

    def build(
        self, model: TabularCMDP, seeds: Sequence[int], policy: TabularSoftmaxPolicy, occupancy: bool = False
    ) -> TabularEstimator:
        """The estimator for one batch (``seeds`` fix the sampling streams; ``policy`` drives the collector)."""
        if self.is_exact:
            return ExactEstimator(model, occupancy=occupancy)
        if occupancy:
            raise ValueError("state_weighting='occupancy' needs estimator 'exact' (d^pi is not estimated by TD).")
        if self.sampler == "generative":
            sampler = GenerativeSampler(model, seeds)
        else:
            torch.manual_seed(int(seeds[0]))  # the actor samples actions with torch's global generator
            env = TabularCMDPEnv(model, batch_size=(len(seeds),), dtype=torch.float64, seed=int(seeds[0]))
            sampler = CollectorSampler(env, policy)
        return TDEstimator(
            model, sampler, self.n_samples, self.step_size, self.block_size, self.chunk_size, self.workers
        )
