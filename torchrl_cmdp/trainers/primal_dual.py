"""The tabular primal-dual loop shared by sMDPO, GDA and CBP (SPEC §5)."""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.estimators.exact import ExactEstimator, TabularEstimator
from torchrl_cmdp.keys import KeyedModule
from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.objectives.common import PolicyUpdate

StateWeighting = Literal["initial", "occupancy"]
MultiplierTiming = Literal["current", "next"]


class TrainingDivergedError(FloatingPointError):
    """A non-finite estimate appeared; ``log`` holds every iteration recorded before it."""

    def __init__(self, message: str, log: TensorDict) -> None:
        super().__init__(message)
        self.log = log


class TabularPrimalDualTrainer(KeyedModule):
    """Runs ``T`` primal-dual iterations on a batch ``B`` of independent tabular problems.

    Each iteration, in the seed's order (SPEC §5):

    1. estimate ``Q_r, Q_c, Ĵ_c`` of ``π_t`` with ``estimator``;
    2. form ``Q_L = Q_r + Σ_k λ_k σ_k Q_{c,k}`` and ``A_L = Q_L − Σ_a π_t Q_L`` with ``λ_t``
       (``multiplier_timing="current"``, the seed code) or ``λ_{t+1}`` (``"next"``, the seed's Algorithm 1);
    3. dual step ``λ_{t+1} = multiplier.step(Ĵ_c)``;
    4. primal step ``policy_update(td)``.

    The log has one entry per policy ``π_0 … π_T`` (iteration 0 is the initial policy): the true ``J_r``,
    ``J_c``, ``OG = J_r(π*) − J_r`` and ``CV`` from the model (SPEC §1), the multiplier ``λ_t`` in force
    when ``π_t`` was evaluated, and the estimates ``Ĵ_r``, ``Ĵ_c`` the updates used.

    Args:
        model: the CMDP (true values for the metrics).
        policy: the batched tabular policy.
        policy_update: the primal step.
        multiplier: the Lagrange multipliers and their update rule.
        estimator: how ``Q`` and ``J`` are obtained (:class:`ExactEstimator` for model-based runs).
        optimal_value: ``J_r(π*)`` from :func:`~torchrl_cmdp.exact.solve_cmdp`.
        state_weighting: sMDPO's ``w(s)``: ``"initial"`` (ρ, the seed) or ``"occupancy"`` (normalised
            ``d^{π_t}``, FMA-PG theory).
    """

    #: the keys it writes for the primal update (those of :class:`PolicyUpdate`)
    _AcceptedKeys = PolicyUpdate._AcceptedKeys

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
        self.lagrangian.set_keys(
            advantage="q_reward", cost_advantage="q_cost", multiplier="multiplier", lagrangian_advantage="q_value"
        )

    def train(self, iterations: int, description: str = "") -> TensorDict:
        """Run ``iterations`` updates; returns the log, a TensorDict of batch ``[iterations + 1, *B]``."""
        if int(iterations) != iterations or iterations < 0:
            raise ValueError(f"iterations must be a non-negative integer, got {iterations}.")
        constraints = self.model.constraints
        ekeys, tkeys = self.estimator.tensor_keys, self.evaluator.tensor_keys
        records: dict[str, list[torch.Tensor]] = {name: [] for name in _LOG_KEYS}
        bar = tqdm(range(iterations + 1), desc=description or "primal-dual", disable=not self.progress)
        for t in bar:
            probs = self.policy.probs()
            estimates = self.estimator(probs)
            truth = estimates if self.estimator.is_exact else self.evaluator(probs)
            j_reward, j_cost = truth.get(tkeys.j_reward), truth.get(tkeys.j_cost)
            j_reward_hat, j_cost_hat = estimates.get(ekeys.j_reward), estimates.get(ekeys.j_cost)
            q_reward, q_cost = estimates.get(ekeys.q_reward), estimates.get(ekeys.q_cost)
            lam_t = self.multiplier.value.clone()
            for name, value in zip(
                _LOG_KEYS,
                (
                    j_reward,
                    j_cost,
                    self.optimal_value - j_reward,
                    constraints.violation(j_cost),
                    lam_t,
                    j_reward_hat,
                    j_cost_hat,
                ),
                strict=True,
            ):
                records[name].append(value)
            probe = j_reward_hat + j_cost_hat.sum(-1) + q_reward.sum((-2, -1)) + q_cost.sum((-3, -2, -1))
            if not torch.isfinite(probe).all():
                raise self._diverged(t, estimates, records)
            if t < iterations:
                self.multiplier.step(j_cost_hat)
                lam = lam_t if self.multiplier_timing == "current" else self.multiplier.value
                mixed = TensorDict(q_reward=q_reward, q_cost=q_cost, multiplier=lam, batch_size=probs.shape[:-2])
                q_value = self.lagrangian(mixed).get("q_value")
                advantage = q_value - (probs * q_value).sum(-1, keepdim=True)
                self.policy_update(
                    TensorDict(
                        {
                            self.tensor_keys.probs: probs,
                            self.tensor_keys.q_value: q_value,
                            self.tensor_keys.advantage: advantage,
                            self.tensor_keys.state_weight: self._state_weight(estimates, probs),
                        },
                        batch_size=probs.shape[:-2],
                    )
                )
        return _stack(records)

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

    @staticmethod
    def _diverged(t: int, estimates: TensorDict, records: dict[str, list[torch.Tensor]]) -> TrainingDivergedError:
        bad = [key for key, value in estimates.items(True, True) if not torch.isfinite(value).all()]
        entries = torch.zeros(estimates.batch_size, dtype=torch.bool)
        for key in bad:
            value = estimates.get(key)
            entries |= ~torch.isfinite(value.reshape(*estimates.batch_size, -1)).all(-1)
        where = torch.nonzero(entries.reshape(-1)).flatten()[:10].tolist()
        kept = {name: values[:-1] for name, values in records.items()}
        return TrainingDivergedError(
            f"non-finite estimates {bad} at iteration {t} in batch entries {where}: a step size is too large for "
            f"these entries. The log up to iteration {t - 1} is kept.",
            _stack(kept),
        )


_LOG_KEYS = ("j_reward", "j_cost", "optimality_gap", "violation", "multiplier", "j_reward_hat", "j_cost_hat")


def _stack(records: dict[str, list[torch.Tensor]]) -> TensorDict:
    """Per-iteration lists → a TensorDict of batch ``[n_iterations, *B]``."""
    if not records["j_reward"]:
        return TensorDict({}, batch_size=[0])
    stacked = {name: torch.stack(values, 0) for name, values in records.items()}
    return TensorDict(stacked, batch_size=stacked["j_reward"].shape)
