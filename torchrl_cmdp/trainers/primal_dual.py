"""The tabular primal-dual loop shared by sMDPO, GDA and CBP (docs/reference.md §5)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.estimators.exact import ExactEstimator, TabularEstimator
from torchrl_cmdp.io.checkpoint import Checkpoints
from torchrl_cmdp.keys import KeyedModule
from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.updates.base import PolicyUpdate
from torchrl_cmdp.utils import check_count, expand_right, zero_entries

StateWeighting = Literal["initial", "occupancy"]
MultiplierTiming = Literal["current", "next"]


class TabularPrimalDualTrainer(KeyedModule):
    """Runs ``T`` primal-dual iterations on a batch ``B`` of independent tabular problems.

    Each iteration, in the reference code's order (docs/reference.md §5):

    1. estimate ``Q_r, Q_c, Ĵ_c`` of ``π_t`` with ``estimator``;
    2. form ``Q_L = Q_r + Σ_k λ_k σ_k Q_{c,k}`` and ``A_L = Q_L − Σ_a π_t Q_L`` with ``λ_t``
       (``multiplier_timing="current"``, the reference code) or ``λ_{t+1}`` (``"next"``, the paper's Algorithm 1);
    3. dual step ``λ_{t+1} = multiplier.step(Ĵ_c)``;
    4. primal step ``policy_update(td)``.

    The stages are methods — :meth:`estimate` (1), :meth:`record` (the log's entry), :meth:`dual_step` (3),
    :meth:`primal_step` (2 and 4) — that :func:`iterate` runs in that order; ``recipes/gridworld.py`` writes the
    same loop out and hands it to :func:`~torchrl_cmdp.trainers.run_tabular_sweep`.

    The log has one entry per policy ``π_0 … π_T`` (iteration 0 is the initial policy): the true ``J_r``,
    ``J_c``, ``OG = J_r(π*) − J_r`` and ``CV`` from the model (docs/reference.md §1), the multiplier ``λ_t`` in force
    when ``π_t`` was evaluated, and the estimates ``Ĵ_r``, ``Ĵ_c`` the updates used.

    Args:
        model: the CMDP (true values for the metrics).
        policy: the batched tabular policy.
        policy_update: the primal step.
        multiplier: the Lagrange multipliers and their update rule.
        estimator: how ``Q`` and ``J`` are obtained (:class:`ExactEstimator` for model-based runs).
        optimal_value: ``J_r(π*)`` from :func:`~torchrl_cmdp.exact.solve_cmdp`.
        state_weighting: sMDPO's ``w(s)``: ``"initial"`` (ρ, the reference code) or ``"occupancy"`` (normalised
            ``d^{π_t}``, FMA-PG theory).
    """

    #: the keys it writes for the primal update (those of :class:`PolicyUpdate`)
    _AcceptedKeys = PolicyUpdate._AcceptedKeys

    def set_keys(self, **kwargs) -> None:  # noqa: ANN003
        """Rename the keys of the primal update's inputs; forwarded to ``policy_update`` (which the trainer
        always writes for under its current names)."""
        self.policy_update.set_keys(**kwargs)

    def __init__(
        self,
        model: TabularCMDP,
        policy: TabularSoftmaxPolicy,
        policy_update: PolicyUpdate,
        multiplier: LagrangeMultiplier,
        estimator: TabularEstimator,
        optimal_value: float,
        *,
        state_weighting: StateWeighting = "initial",
        multiplier_timing: MultiplierTiming = "current",
        progress: bool = True,
    ) -> None:
        super().__init__()
        if state_weighting not in ("initial", "occupancy"):
            raise ValueError(f"state_weighting must be 'initial' or 'occupancy', got {state_weighting!r}.")
        if multiplier_timing not in ("current", "next"):
            raise ValueError(f"multiplier_timing must be 'current' or 'next', got {multiplier_timing!r}.")
        self.model = model
        self.policy = policy
        self.policy_update = policy_update
        self.multiplier = multiplier
        self.estimator = estimator
        self.evaluator = estimator if estimator.is_exact else ExactEstimator(model)
        self.optimal_value = float(optimal_value)
        self.state_weighting = state_weighting
        self.multiplier_timing = multiplier_timing
        self.progress = progress
        #: Q_L = Q_r + Σ_k λ_k σ_k Q_{c,k}: the Lagrangian-advantage module on Q-values (docs/algorithms.md §protocol)
        self.lagrangian = LagrangianAdvantage(model.constraints)
        self.lagrangian.set_keys(advantage="q_reward", cost_advantage="q_cost", lagrangian_advantage="q_value")
        #: per batch entry, the iteration at which it diverged (−1: healthy)
        self.register_buffer("diverged_at", torch.full(tuple(policy.batch_shape), -1, dtype=torch.long))

    def train(
        self,
        iterations: int,
        description: str = "",
        *,
        resume: dict[str, Any] | None = None,
        checkpoint: Callable[[dict[str, Any]], None] | None = None,
        checkpoints: Checkpoints | None = None,
    ) -> TensorDict:
        """Run ``iterations`` updates (:func:`iterate`); returns the log, a TensorDict of batch ``[iterations + 1,
        *B]``.

        A batch entry whose policy or estimates stop being finite is **isolated** (docs/conventions.md
        §divergence): :attr:`diverged_at` records the iteration, its inputs are replaced by harmless values
        (uniform policy, zero estimates) so that it cannot disturb the sampler or the updates, and the healthy
        entries run to the end. Its log entries from that iteration on are meaningless (the tidy tables drop them).

        Args:
            iterations: ``T``.
            description: the progress bar's label.
            resume: a state from :meth:`snapshot` (passed to ``checkpoint``) to continue from.
            checkpoint: called with :meth:`snapshot` whenever ``checkpoints`` says one is due (the caller saves it
                in its layout: the sweep keeps its finished groups beside it).
            checkpoints: the period (:meth:`Checkpoints.due`); ``None``: never.
        """
        iterations = check_count(iterations, "iterations", minimum=0)

        def save(t: int) -> None:
            if checkpoint is not None and checkpoints is not None and checkpoints.due(t):
                checkpoint(self.snapshot(t))

        iterate(self, self.resume(resume), iterations, save, description)
        return self.log()

    def resume(self, state: dict[str, Any] | None) -> int:
        """Load a :meth:`snapshot` (``None``: start afresh, an empty log); the iteration to continue at."""
        self._records = {name: [] for name in _LOG_KEYS}
        if state is None:
            return 0
        self.load_state_dict(state["modules"])
        if state["t"]:
            self._records = {name: list(state["log"][name].unbind(0)) for name in _LOG_KEYS}
        return int(state["t"])

    def estimate(self, t: int) -> tuple[torch.Tensor, TensorDict, TensorDict]:
        """``π_t``, its estimates and its true values (the estimates where they are exact); an entry whose policy or
        estimates are not finite is isolated at ``t`` first."""
        ekeys, tkeys = self.estimator.tensor_keys, self.evaluator.tensor_keys
        probs = self.policy.probs()
        probs = self._isolate(t, _entry_finite(probs, 2), probs)
        batch = probs.shape[:-2]
        estimates = self.estimator(TensorDict({ekeys.probs: probs}, batch_size=batch))
        truth = estimates if self.estimator.is_exact else self.evaluator(TensorDict({tkeys.probs: probs}, batch))
        finite = torch.stack([_entry_finite(v, v.ndim - len(self.batch_shape)) for v in estimates.values()], 0)
        estimates = self._isolate(t, finite.all(0), estimates)
        truth = estimates if self.estimator.is_exact else self._isolate(t, None, truth)
        return probs, estimates, truth

    def record(self, estimates: TensorDict, truth: TensorDict, lam: torch.Tensor) -> None:
        """The log's entry of ``π_t``: the true ``J_r``, ``J_c``, ``OG``, ``CV``, the ``λ_t`` in force and the
        estimates ``Ĵ_r``, ``Ĵ_c`` the step uses."""
        ekeys, tkeys = self.estimator.tensor_keys, self.evaluator.tensor_keys
        j_reward, j_cost = truth.get(tkeys.j_reward), truth.get(tkeys.j_cost)
        logged = (j_reward, j_cost, self.optimal_value - j_reward, self.model.constraints.violation(j_cost), lam,
                  estimates.get(ekeys.j_reward), estimates.get(ekeys.j_cost))  # fmt: skip
        for name, value in zip(_LOG_KEYS, logged, strict=True):
            self._records[name].append(value)

    def dual_step(self, estimates: TensorDict) -> None:
        """``λ_{t+1}`` from the estimated ``Ĵ_c`` (the multiplier's rule and projection)."""
        self.multiplier.step(estimates.get(self.estimator.tensor_keys.j_cost))

    def primal_step(self, probs: torch.Tensor, estimates: TensorDict, lam: torch.Tensor) -> None:
        """The policy update on ``Q_L`` mixed with ``λ_t = lam`` (``multiplier_timing="current"``) or with the
        multiplier's value after the dual step, ``λ_{t+1}`` (``"next"``)."""
        ekeys = self.estimator.tensor_keys
        lam = lam if self.multiplier_timing == "current" else self.multiplier.value
        mixed = TensorDict(
            q_reward=estimates.get(ekeys.q_reward), q_cost=estimates.get(ekeys.q_cost), lagrange_multiplier=lam,
            batch_size=probs.shape[:-2],
        )  # fmt: skip
        q_value = self.lagrangian(mixed).get("q_value")
        advantage = q_value - (probs * q_value).sum(-1, keepdim=True)
        inputs = {"probs": probs, "q_value": q_value, "advantage": advantage}
        if "state_weight" in self.policy_update.tensor_keys.__dataclass_fields__:
            inputs["state_weight"] = self._state_weight(estimates, probs)
        keys = self.policy_update.tensor_keys  # the update's names, renamed or not
        self.policy_update(TensorDict({getattr(keys, k, k): v for k, v in inputs.items()}, batch_size=probs.shape[:-2]))

    @property
    def batch_shape(self) -> torch.Size:
        return self.policy.batch_shape

    def log(self) -> TensorDict:
        """The log of the iterations recorded so far, a TensorDict of batch ``[iterations, *B]`` (also the partial
        metrics after a failure)."""
        return _stack(getattr(self, "_records", {name: [] for name in _LOG_KEYS}))

    def snapshot(self, t: int) -> dict[str, Any]:
        """Everything :meth:`train` needs to continue at iteration ``t``: the modules' state (policies, λ and the
        rule's state, the update's state such as KT's wealth, the samplers' random streams, :attr:`diverged_at`)
        and the log of iterations ``0 … t − 1``."""
        log = _stack({name: values[:t] for name, values in self._records.items()})
        return {"t": t, "modules": self.state_dict(), "log": log}

    def _isolate(self, t: int, finite: torch.Tensor | None, values: Any) -> Any:
        """Mark entries with ``finite = False`` as diverged at ``t``; replace every diverged entry's ``values``
        (policy probabilities ``[*B, S, A]`` or an estimates TensorDict) by the uniform policy or zeros."""
        if finite is not None:
            newly = ~finite & (self.diverged_at < 0)
            self.diverged_at = torch.where(newly, t, self.diverged_at)
        dead = self.diverged_at >= 0
        if not isinstance(values, torch.Tensor):
            return zero_entries(values, dead)
        return torch.where(expand_right(dead, values.ndim), 1.0 / values.shape[-1], values) if dead.any() else values

    def _state_weight(self, estimates: TensorDict, probs: torch.Tensor) -> torch.Tensor:
        if self.state_weighting == "initial":
            return self.model.rho.to(probs).expand(probs.shape[:-1])
        key = self.estimator.tensor_keys.state_occupancy
        if key not in estimates.keys():
            raise ValueError(
                f"state_weighting='occupancy' needs the estimator to provide {key!r} "
                "(ExactEstimator(model, occupancy=True))."
            )
        return estimates.get(key)


def iterate(
    trainer: TabularPrimalDualTrainer, start: int, iterations: int, save: Callable[[int], None], description: str = ""
) -> None:
    """The loop, every batch entry at once, from iteration ``start`` (docs/reference.md §5): evaluate ``π_t``, log
    it with ``λ_t``, then (before ``T``) the dual step and the primal step; ``save(t + 1)`` after each (it saves
    when a checkpoint is due). ``recipes/gridworld.py`` writes the same loop out."""
    bar = tqdm(range(start, iterations + 1), desc=description or "primal-dual", disable=not trainer.progress)
    for t in bar:
        probs, estimates, truth = trainer.estimate(t)
        lam = trainer.multiplier.value.clone()
        trainer.record(estimates, truth, lam)
        if t < iterations:
            trainer.dual_step(estimates)
            trainer.primal_step(probs, estimates, lam)
            save(t + 1)


_LOG_KEYS = ("j_reward", "j_cost", "optimality_gap", "violation", "multiplier", "j_reward_hat", "j_cost_hat")


def _entry_finite(x: torch.Tensor, event_dims: int) -> torch.Tensor:
    """Per batch entry: whether every value of its ``event_dims`` trailing dimensions is finite."""
    finite = torch.isfinite(x)
    return finite.flatten(x.ndim - event_dims).all(-1) if event_dims else finite


def _stack(records: dict[str, list[torch.Tensor]]) -> TensorDict:
    """Per-iteration lists → a TensorDict of batch ``[n_iterations, *B]``."""
    if not records["j_reward"]:
        return TensorDict({}, batch_size=[0])
    stacked = {name: torch.stack(values, 0) for name, values in records.items()}
    return TensorDict(stacked, batch_size=stacked["j_reward"].shape)
