"""sMDPO: the FMA-PG surrogate as the primal step, projected gradient descent on λ (docs/algorithms.md §sMDPO);
tabular, linear and neural (its neural form: :func:`~torchrl_cmdp.algorithms.neural.neural` with the ``neural_smdpo``
preset)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.algorithms.base import Algorithm, LinearParts, TabularParts, step_sizes
from torchrl_cmdp.algorithms.neural import neural
from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.keys import Keyed
from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.modules.linear import LinearSoftmaxPolicy, gather_features, make_feature_actor
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier, ProjectedGradientDescent
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy
from torchrl_cmdp.objectives.smdpo import SMDPOLoss
from torchrl_cmdp.transforms.tile_coding import TileCoder
from torchrl_cmdp.updates import SMDPOPolicyUpdate, TabularSMDPOUpdate
from torchrl_cmdp.updates.base import SampledStepKeys, sampled_step_inputs


def tabular(
    model: TabularCMDP,
    seeds: Sequence[int],
    max_multiplier,
    initial_multiplier: float,
    *,
    actor_optimizer: Mapping[str, Any],
    dual: Mapping[str, Any],
    eta,
    inner_steps: int,
    state_weighting: str,
) -> TabularParts:
    """Uniform ``π₀``; the closed-form surrogate gradient, ``m`` steps of size ``actor_optimizer.lr`` (α_π);
    projected gradient descent on λ of step ``dual.lr`` (α_λ) (docs/reference.md §5.1)."""
    policy_lr, lambda_lr = step_sizes(actor_optimizer, dual)
    policy = TabularSoftmaxPolicy.uniform((len(seeds),), model.n_states, model.n_actions)
    update = TabularSMDPOUpdate(policy, eta=eta, lr=policy_lr, inner_steps=inner_steps)
    multiplier = LagrangeMultiplier(
        model.constraints,
        ProjectedGradientDescent(lambda_lr),
        max_multiplier,
        (len(seeds),),
        initial_multiplier=initial_multiplier,
    )
    return TabularParts(policy, update, multiplier, state_weighting)


class LinearSMDPOStep(Keyed):
    """sMDPO's primal step on a linear softmax policy: ``Q̂_L = Q̂_r + Σ_k ±λ_k Q̂_{c_k}`` on every sampled state's
    actions from the LSTDQ weights, ``Â_L = Q̂_L − Σ_a π_t Q̂_L``, then ``m`` autograd steps on the surrogate over
    the sampled (s, a) weighted uniformly over each problem's valid samples (docs/reference.md §5.1). Reads the
    estimates' ``weights`` and ``samples`` (:class:`~torchrl_cmdp.estimators.on_policy.LSTDQTrajectoryEstimator`)."""

    @dataclass
    class _AcceptedKeys(SampledStepKeys):
        weights: NestedKey = "weights"
        samples: NestedKey = "samples"

    def __init__(self, policy: LinearSoftmaxPolicy, constraints: ConstraintSet, eta, lr, inner_steps: int):
        super().__init__()
        self.policy = policy
        self.lagrangian = LagrangianAdvantage(constraints)
        loss = SMDPOLoss(make_feature_actor(policy), eta=eta, reduction="sum")
        self.update = SMDPOPolicyUpdate(loss, lr, inner_steps)

    def __call__(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        _, estimates, multiplier, dead = sampled_step_inputs(self, tensordict)
        samples, weights = estimates[self.tensor_keys.samples], estimates[self.tensor_keys.weights]
        with torch.no_grad():
            q = gather_features(weights, samples["tile_indices"])  # [B, M, A, 1+K]
            mix = TensorDict(
                advantage=q[..., 0], cost_advantage=q[..., 1:], lagrange_multiplier=multiplier,
                batch_size=multiplier.shape[:1],
            )  # fmt: skip
            q_l = self.lagrangian(mix).get("lagrangian_advantage")  # Q_L [B, M, A]
            log_probs = torch.log_softmax(samples["logits"], -1)  # π_t's, written by the collector's actor
            advantage = q_l - (log_probs.exp() * q_l).sum(-1, keepdim=True)
            a = samples["action"].unsqueeze(-1)
            mask = samples["mask"].to(torch.float64)
            batch = TensorDict(
                tile_indices=samples["tile_indices"],
                action=samples["action"],
                advantage=advantage.gather(-1, a).squeeze(-1),
                action_log_prob=log_probs.gather(-1, a).squeeze(-1),
                sample_weight=mask / mask.sum(-1, keepdim=True).clamp_min(1.0),
                batch_size=samples.shape,
            )
        self.update(batch)
        with torch.no_grad():
            self.policy.weights[dead] = 0.0  # an isolated problem keeps the uniform policy
        return {}


def linear(
    seeds: Sequence[int],
    coder: TileCoder,
    constraints: ConstraintSet,
    gamma: float,
    max_multiplier: float,
    *,
    actor_optimizer: Mapping[str, Any],
    dual: Mapping[str, Any],
    eta,
    inner_steps: int,
    init_std: float,
) -> LinearParts:
    """``θ₀ ~ N(0, init_std²)`` per seed (the reference code: 1), :class:`LinearSMDPOStep` of step
    ``actor_optimizer.lr``, projected GD on λ of step ``dual.lr``."""
    policy_lr, lambda_lr = step_sizes(actor_optimizer, dual)
    policy = LinearSoftmaxPolicy.normal(seeds, coder.n_features, init_std)
    step = LinearSMDPOStep(policy, constraints, eta, policy_lr, inner_steps)
    return LinearParts(policy, step, ProjectedGradientDescent(lambda_lr))


ALGORITHM = Algorithm(
    "smdpo", tabular, linear, neural, ("actor_optimizer.lr", "dual.lr", "eta"), ("inner_steps", "state_weighting")
)
