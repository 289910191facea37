"""The sampled, on-policy primal-dual protocol stage by stage, for every problem (seed) of a batch at once
(docs/algorithms.md §protocol). A recipe runs the stages in order each iteration (``recipes/safe_control.py``,
``recipes/cartpole.py``):

1. :meth:`~OnPolicyPrimalDual.seed_iteration` — every random stream of iteration ``t`` from ``(seed_p, t)``;
2. :meth:`~OnPolicyPrimalDual.collect` — a batch ``[*P, N, T]`` of ``π_t`` from a TorchRL collector (envs reset
   at each iteration);
3. :meth:`~OnPolicyPrimalDual.estimate` — the per-problem estimates: the dual step's ``cost_estimate`` ``Ĉ`` and
   what the primal step reads (GAE advantages for a neural policy, LSTDQ weights for CartPole's linear ones; see
   :mod:`torchrl_cmdp.estimators.on_policy`);
4. :meth:`~OnPolicyPrimalDual.dual_step` — ``λ ← rule(λ, Ĉ)``: before the primal step for OmniSafe's order
   (``multiplier_timing="next"``), after it for the reference code's (``"current"``);
5. :meth:`~OnPolicyPrimalDual.primal_step` — the Lagrangian advantage and the policy step (epochs of a TorchRL loss,
   :class:`~torchrl_cmdp.updates.epochs.LossEpochs`, or a linear policy's step) on the ``λ`` the multiplier holds.

A problem the estimator flags as non-finite, or the primal step reports as ``diverged`` (a non-finite loss or
parameter), is isolated (docs/conventions.md §divergence): :attr:`~OnPolicyPrimalDual.diverged_at` records the
iteration, its estimates are zeroed and its λ kept so that it cannot disturb the rest, the primal step never steps
it again, and the others go on.
Random streams: with ``reseed=True`` every draw of iteration ``t`` comes from per-problem generators seeded by
``(seed_p, t)``; with ``False`` the parts own per-problem streams (CartPole's linear actor and env), saved in their
state. Either way a seed's rows do not depend on the other seeds of the batch, and ``state_dict`` /
``load_state_dict`` resume a run exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.collectors import BaseCollector
from torchrl.envs import Compose, EnvBase

from torchrl_cmdp.modules.multipliers import LagrangeMultiplier
from torchrl_cmdp.trainers.collectors import collector_kind
from torchrl_cmdp.transforms.normalization import RunningObservationNorm
from torchrl_cmdp.updates.base import PrimalStep, SampledStepKeys
from torchrl_cmdp.utils import TrainingDivergedError, zero_entries


class OnPolicyPrimalDual(nn.Module):
    """The parts of an on-policy primal-dual run and its per-problem bookkeeping; a recipe calls the stages.

    Args:
        env: the constrained env, batch ``[*P, N]`` (torch-native, one row of ``N`` envs per problem) or ``[N]``
            (``P = ()``, e.g. a gymnasium vector env).
        collector: the TorchRL collector of ``actor`` on ``env`` (:func:`make_collector`), one batch per iteration.
        actor: the stochastic policy the collector runs.
        estimator: ``batch [*P, N, T] → estimates [*P]`` with its ``cost_estimate`` key (and optionally a
            ``finite`` one) and its ``metric_keys`` (:mod:`torchrl_cmdp.estimators.on_policy`).
        multiplier: ``λ[*P, K]`` and its dual rule.
        primal_update: a :class:`~torchrl_cmdp.updates.base.PrimalStep` reading
            :class:`~torchrl_cmdp.updates.base.SampledStepKeys`.
        seeds: the problems' run numbers.
        reseed: seed the parts' per-problem streams from ``(seed_p, t)`` at every iteration (``False``: the parts'
            own per-problem streams run on, saved in their state).
        device: where the batch goes for the estimator and the primal update.
    """

    def __init__(
        self,
        env: EnvBase,
        collector: BaseCollector,
        actor: TensorDictModuleBase,
        estimator: nn.Module,
        multiplier: LagrangeMultiplier,
        primal_update: PrimalStep,
        *,
        seeds: Sequence[int],
        reseed: bool,
        device: torch.device | str,
    ) -> None:
        super().__init__()
        self.env, self.collector, self.actor = env, collector, actor
        self.estimator, self.multiplier, self.primal_update = estimator, multiplier, primal_update
        self.seeds = [int(s) for s in seeds]
        self.problem_shape = tuple(multiplier.value.shape[:-1])
        n_problem_dims = len(self.problem_shape)
        if tuple(env.batch_size[:n_problem_dims]) != self.problem_shape or env.batch_size.numel() == 0:
            raise ValueError(
                f"env batch {tuple(env.batch_size)} must start with the multiplier's problems {self.problem_shape}."
            )
        _check_action_spec(actor, env)
        self.reseed = bool(reseed)
        self.device = torch.device(device)
        self.collector_kind = collector_kind(collector)
        if self.collector_kind != "single" and any(isinstance(t, RunningObservationNorm) for t in _transforms(env)):
            raise ValueError(
                f"collector.kind={self.collector_kind} needs env.normalize_observations=false: the statistics would "
                "live in the worker processes."
            )
        self.frames = 0
        #: per problem, the iteration at which it diverged (−1: healthy)
        self.diverged_at = torch.full(self.problem_shape, -1, dtype=torch.long)

    @property
    def alive(self) -> torch.Tensor:
        """``[*P]``: the problems not isolated."""
        return self.diverged_at < 0

    def diverged_seeds(self) -> list[dict[str, int]]:
        """``[{"seed": s, "iteration": t}]``: each isolated seed and the iteration it diverged at."""
        return [
            {"seed": self.seeds[p], "iteration": int(self.diverged_at.reshape(-1)[p])}
            for p in (~self.alive).reshape(-1).nonzero().flatten().tolist()
        ]

    # ------------------------------------------------------------------------------------------------ the stages
    def seed_iteration(self, iteration: int) -> None:
        """Seed every random stream of ``iteration`` problem by problem, from ``(seed_p, iteration)`` (only with
        ``reseed=True``): each part with a ``seed_problems`` method (the actor's sampler, the primal update's
        minibatch order, the env's resets) gets one seed per problem, so a seed's draws never depend on the other
        seeds of the batch (docs/conventions.md §seeds). An env without ``seed_problems`` (a user's) is seeded
        through the collector from ``(seeds, iteration)``."""
        if not self.reseed:
            return
        per_problem = [hash((seed, int(iteration))) % (2**31 - 1) for seed in self.seeds]
        base = _base_env(self.env)
        for part in (self.actor, self.primal_update, base if self.collector_kind == "single" else None):
            if hasattr(part, "seed_problems"):
                part.seed_problems(per_problem)
        if self.collector_kind != "single" or not hasattr(base, "seed_problems"):
            self.collector.set_seed(hash((*self.seeds, int(iteration))) % (2**31 - 1))

    def collect(self) -> TensorDictBase:
        """One batch of ``π_t``: ``[*P, N, T]`` on the run's device, whatever the collector kind; counts the frames
        per problem and then updates the env's observation-normalisation statistics for the next batch (this one
        keeps the statistics it was collected with)."""
        data = self.collector.next()
        if self.collector_kind == "ray":  # the workers' batches stacked first: [w, *P, N/w, T] → [*P, N, T]
            n = len(self.problem_shape)
            data = data.permute(*range(1, n + 1), 0, *range(n + 1, data.batch_dims)) if n else data
            data = data.reshape(*self.problem_shape, -1, data.shape[-1])
        self.frames += data.numel() // max(math.prod(self.problem_shape), 1)
        for transform in _transforms(self.env):
            if isinstance(transform, RunningObservationNorm):
                transform.update_(data.get("observation"))
        return data.to(self.device)

    def estimate(self, iteration: int, data: TensorDictBase) -> TensorDictBase:
        """The estimator on the batch; a problem it flags (``finite = False``) is recorded as diverged at
        ``iteration``, and every diverged problem's estimates are zeroed."""
        estimates = self.estimator(data)
        finite = getattr(self.estimator.tensor_keys, "finite", None)
        if finite is not None:
            newly = ~estimates.get(finite) & self.alive
            self.diverged_at = torch.where(newly, iteration, self.diverged_at)
        return zero_entries(estimates, ~self.alive)

    def cost_estimate(self, estimates: TensorDictBase) -> torch.Tensor:
        """``Ĉ [*P, K]``: what the dual step reads."""
        return estimates.get(self.estimator.tensor_keys.cost_estimate)

    def dual_step(self, cost_hat: torch.Tensor) -> None:
        """``λ ← rule(λ, Ĉ)``; a diverged problem's ``λ`` stays as it was."""
        before = self.multiplier.value.clone()
        self.multiplier.step(cost_hat)
        dead = (~self.alive).unsqueeze(-1)
        if dead.any():
            self.multiplier.value = torch.where(dead, before, self.multiplier.value)

    def primal_step(self, iteration: int, data: TensorDictBase, estimates: TensorDictBase) -> dict[str, Any]:
        """The primal update's step on the batch, its estimates and the ``λ`` the multiplier holds now, then
        :meth:`primal_done`. Returns the step's diagnostics."""
        keys = getattr(self.primal_update, "tensor_keys", SampledStepKeys())
        td = TensorDict(batch_size=self.problem_shape)
        td.set(keys.batch, data)
        td.set(keys.estimates, estimates)
        td.set(keys.lagrange_multiplier, self.multiplier.value)
        td.set(keys.dead, ~self.alive)
        try:
            diagnostics = dict(self.primal_update(td))
        except TrainingDivergedError as error:
            raise TrainingDivergedError(f"at iteration {iteration}: {error}") from error
        return self.primal_done(iteration, diagnostics)

    def primal_done(self, iteration: int, diagnostics: dict[str, Any]) -> dict[str, Any]:
        """After the primal step of ``iteration``: a seed its ``diagnostics`` report as ``diverged`` is isolated
        from ``iteration`` on (the step froze it; with no seed dim, an error), and the collector gets the new
        weights. Returns the other diagnostics."""
        diverged = diagnostics.pop("diverged", None)
        if diverged is not None and diverged.any():
            if not self.problem_shape:
                raise TrainingDivergedError(f"at iteration {iteration}: a non-finite loss or actor parameter.")
            self.diverged_at = torch.where(diverged & self.alive, iteration, self.diverged_at)
        self.collector.update_policy_weights_()
        return diagnostics

    def metrics(
        self, estimates: TensorDictBase, multiplier: torch.Tensor, seconds: float, diagnostics: dict[str, Any]
    ) -> TensorDict:
        """One iteration's metrics, a TensorDict of batch ``P``: ``frames``, the estimator's ``metric_keys``,
        ``violation`` of ``Ĉ``, the ``multiplier`` ``λ_t`` in force when ``π_t`` collected, ``seconds`` and the
        primal step's diagnostics."""
        return TensorDict(
            frames=torch.full(self.problem_shape, self.frames, dtype=torch.long),
            **{key: estimates.get(key) for key in self.estimator.metric_keys},
            violation=self.multiplier.constraints.violation(self.cost_estimate(estimates)),
            multiplier=multiplier,
            seconds=torch.full(self.problem_shape, seconds, dtype=torch.float64),
            **diagnostics,
            batch_size=self.problem_shape,
        )

    # ------------------------------------------------------------------------------------------------ state
    def state_dict(self, *args, **kwargs) -> dict:  # type: ignore[override]
        """Everything a resumed run needs: the actor (with its random streams), the primal update's state
        (critics, optimisers), the estimator's (e.g. the cost window), the multiplier (with its rule's state),
        the env's (its transforms, e.g. observation-normalisation statistics, and its start-state streams), the
        frame count and the diverged problems."""
        return {
            "actor": self.actor.state_dict(),
            "primal_update": self.primal_update.state_dict() if isinstance(self.primal_update, nn.Module) else {},
            "estimator": self.estimator.state_dict(),
            "multiplier": self.multiplier.state_dict(),
            "env": self.env.state_dict(),
            # reseeded at every iteration otherwise: only the streams that run on are state
            "env_rng": _base_env(self.env).rng_state()
            if not self.reseed and hasattr(_base_env(self.env), "rng_state")
            else None,
            "frames": self.frames,
            "diverged_at": self.diverged_at.clone(),
        }

    def load_state_dict(self, state: dict, strict: bool = True, assign: bool = False):  # type: ignore[override]
        self.actor.load_state_dict(state["actor"])
        if isinstance(self.primal_update, nn.Module):
            self.primal_update.load_state_dict(state["primal_update"])
        self.estimator.load_state_dict(state["estimator"])
        self.multiplier.load_state_dict(state["multiplier"])
        self.env.load_state_dict(state["env"])
        if state["env_rng"] is not None:
            _base_env(self.env).set_rng_state(state["env_rng"])
        self.frames = int(state["frames"])
        self.diverged_at = state["diverged_at"].clone()
        self.collector.update_policy_weights_()

    def shutdown(self) -> None:
        self.collector.shutdown()


def _transforms(env: EnvBase) -> list[Any]:
    """The transforms of ``env`` (a ``Compose`` unpacked; none for a plain env)."""
    transform = getattr(env, "transform", None)
    return [] if transform is None else list(transform) if isinstance(transform, Compose) else [transform]


def observation_norm(env: EnvBase) -> RunningObservationNorm | None:
    """The env's :class:`~torchrl_cmdp.transforms.RunningObservationNorm` (``None``: observations not normalised)."""
    return next((t for t in _transforms(env) if isinstance(t, RunningObservationNorm)), None)


def _base_env(env: EnvBase) -> EnvBase:
    return getattr(env, "base_env", env)


def _check_action_spec(actor: TensorDictModuleBase, env: EnvBase) -> None:
    """An actor built for another action space fails here, naming both specs, not deep inside the collector."""
    spec = getattr(actor, "spec", None)
    spec = spec.get("action", None) if spec is not None and hasattr(spec, "keys") else spec
    expected = env.action_spec
    if spec is None:
        return
    if (
        type(spec) is not type(expected)
        or spec.shape != expected.shape
        or getattr(spec, "space", None) != getattr(expected, "space", None)
    ):
        raise ValueError(
            f"the actor's action spec {type(spec).__name__}{tuple(spec.shape)} does not match the env's "
            f"action_spec {type(expected).__name__}{tuple(expected.shape)}."
        )
