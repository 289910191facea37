"""sMDPO: the constrained FMA-PG surrogate with the log-sum-exp mirror map (SPEC §5.1)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy, tabular_softmax
from torchrl_cmdp.objectives.common import PolicyUpdate
from torchrl_cmdp.utils import as_hyperparameter, expand_right


class SMDPOLoss(LossModule):
    """The sMDPO surrogate over weighted samples ``i`` of the current policy ``π_t``:

    ``ℓ_t(ω) = Σ_i w_i · (A_L(s_i, a_i) + 1/η) · log(π_ω(a_i|s_i) / π_t(a_i|s_i))``  (SPEC §5.1)

    and ``loss_objective = −Σ_problems ℓ_t`` (independent problems sum, so each gets its own gradient).

    * Tabular (expectation form): the samples are all ``(s, a)`` with ``w = w(s) π_t(a|s)``
      (see :func:`tabular_surrogate_samples`); ``w(s)`` is ρ (the seed) or ``d^{π_t}``.
    * Sample form (CartPole): the ``N`` collected transitions with ``w_i = 1/N``.

    The input TensorDict has batch ``[*B, *N]`` where ``B`` (the shape of ``eta``) indexes independent problems.

    Args:
        actor_network: a probabilistic actor (``get_dist``) for ``π_ω``.
        eta: the functional step size ``η > 0`` (float or ``[*B]``).
    """

    @dataclass
    class _AcceptedKeys:
        action: NestedKey = "action"
        sample_log_prob: NestedKey = "action_log_prob"
        advantage: NestedKey = "advantage"
        sample_weight: NestedKey = "sample_weight"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    actor_network: ProbabilisticTensorDictSequential
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(self, actor_network: ProbabilisticTensorDictSequential, eta: float | torch.Tensor) -> None:
        super().__init__()
        self.convert_to_functional(actor_network, "actor_network")
        self.register_buffer("eta", as_hyperparameter(eta, "eta"))

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = [getattr(self.tensor_keys, f) for f in self._AcceptedKeys.__dataclass_fields__]
        return keys + [k for k in self.actor_network.in_keys if k not in keys]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_objective", "surrogate"]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        with self.actor_network_params.to_module(self.actor_network):
            dist = self.actor_network.get_dist(tensordict)
        log_ratio = dist.log_prob(tensordict.get(self.tensor_keys.action)) - tensordict.get(
            self.tensor_keys.sample_log_prob
        )
        advantage = tensordict.get(self.tensor_keys.advantage)
        eta = expand_right(self.eta.to(advantage), advantage.ndim)
        weighted = tensordict.get(self.tensor_keys.sample_weight) * (advantage + 1.0 / eta) * log_ratio
        surrogate = weighted.flatten(self.eta.ndim).sum(-1) if weighted.ndim > self.eta.ndim else weighted
        return TensorDict(loss_objective=-surrogate.sum(), surrogate=surrogate.detach(), batch_size=[])


class SMDPOPolicyUpdate(PolicyUpdate):
    """sMDPO's primal step by autograd: ``ω₀ = θ_t``, then ``m`` steps ``ω ← ω + α_π ∇ℓ_t(ω)``; ``θ_{t+1} = ω_m``.

    Works for any actor :class:`SMDPOLoss` accepts (one batch of samples reused ``m`` times, off-policy,
    SPEC §5.1). ``α_π`` may differ per problem: the actor's parameters must then lead with the batch ``B``.

    Args:
        loss: the surrogate.
        policy_lr: ``α_π > 0`` (float or ``[*B]``).
        inner_steps: ``m ≥ 1``.

    Its input keys are those of ``loss``.
    """

    @dataclass
    class _AcceptedKeys:
        pass

    def __init__(self, loss: SMDPOLoss, policy_lr: float | torch.Tensor, inner_steps: int) -> None:
        super().__init__()
        self.loss = loss
        self.register_buffer("policy_lr", as_hyperparameter(policy_lr, "policy_lr (alpha_pi)"))
        self.inner_steps = _check_inner_steps(inner_steps)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        params = [p for p in self.loss.actor_network_params.values(True, True) if p.requires_grad]
        for _ in range(self.inner_steps):
            loss = self.loss(tensordict)["loss_objective"]
            grads = torch.autograd.grad(loss, params)
            with torch.no_grad():
                for p, g in zip(params, grads, strict=True):
                    p.sub_(expand_right(self.policy_lr.to(p), p.ndim) * g)
        return tensordict


class TabularSMDPOUpdate(PolicyUpdate):
    """sMDPO's primal step for a tabular softmax policy, with the surrogate's gradient in closed form.

    ``∇ℓ_t(ω)[s, a] = w(s) · [π_t(a|s) A_L(s, a) − (1/η)(π_ω(a|s) − π_t(a|s))]``  (SPEC §5.1)

    — exactly what autograd gives for :class:`SMDPOLoss` on :func:`tabular_surrogate_samples` (since
    ``Σ_a π_t A_L = 0``), at a fraction of the cost; the seed's code uses this form. Where
    ``1 + η A_L > 0`` for every action, ``m → ∞`` converges to ``π_{t+1} = π_t · (1 + η A_L)``, the closed form
    ``π_t · max(1 + η A_L, 0)`` of SPEC §5.1. Where ``1 + η A_L(s, a) < 0`` the weight of ``log π_ω(a|s)`` is
    negative, the surrogate is unbounded and the inner loop drives ``π_ω(a|s)`` to 0 instead.

    Args:
        policy: the tabular policy (logits ``θ[*B, S, A]``), updated in place.
        eta: ``η > 0`` (float or ``[*B]``).
        policy_lr: ``α_π > 0`` (float or ``[*B]``).
        inner_steps: ``m ≥ 1``.
    """

    @dataclass
    class _AcceptedKeys:
        probs: NestedKey = "probs"
        advantage: NestedKey = "advantage"
        state_weight: NestedKey = "state_weight"

    def __init__(
        self,
        policy: TabularSoftmaxPolicy,
        eta: float | torch.Tensor,
        policy_lr: float | torch.Tensor,
        inner_steps: int,
    ) -> None:
        super().__init__()
        self.policy = policy
        self.register_buffer("eta", as_hyperparameter(eta, "eta"))
        self.register_buffer("policy_lr", as_hyperparameter(policy_lr, "policy_lr (alpha_pi)"))
        self.inner_steps = _check_inner_steps(inner_steps)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        probs = tensordict.get(self.tensor_keys.probs)
        advantage = tensordict.get(self.tensor_keys.advantage)
        weight = tensordict.get(self.tensor_keys.state_weight).unsqueeze(-1)
        lr = expand_right(self.policy_lr.to(probs), probs.ndim)
        inv_eta = 1.0 / expand_right(self.eta.to(probs), probs.ndim)
        # ω ← ω + α w [π_t (A + 1/η) − π_ω/η]: the first term is fixed during the inner loop.
        constant = lr * weight * probs * (advantage + inv_eta)
        scale = lr * weight * inv_eta
        omega = self.policy.logits
        for _ in range(self.inner_steps):
            omega.add_(constant - scale * tabular_softmax(omega))
        self.policy.recenter_()
        return tensordict


def tabular_surrogate_samples(probs: torch.Tensor, advantage: torch.Tensor, state_weight: torch.Tensor) -> TensorDict:
    """All ``(s, a)`` pairs as weighted samples for :class:`SMDPOLoss` (the expectation form of SPEC §5.1).

    Returns a TensorDict of batch ``[*B, S, A]`` with ``observation = s``, ``action = a``,
    ``sample_weight = w(s) π_t(a|s)``, ``advantage = A_L(s, a)`` and ``action_log_prob = log π_t(a|s)``.
    """
    *batch, S, A = probs.shape
    states = torch.arange(S).view(S, 1).expand(*batch, S, A)
    actions = torch.arange(A).view(1, A).expand(*batch, S, A)
    return TensorDict(
        observation=states,
        action=actions,
        sample_weight=state_weight.unsqueeze(-1) * probs,
        advantage=advantage,
        action_log_prob=probs.log(),
        batch_size=[*batch, S, A],
    )


def _check_inner_steps(inner_steps: int) -> int:
    if int(inner_steps) != inner_steps or inner_steps < 1:
        raise ValueError(f"inner_steps (m) must be an integer >= 1, got {inner_steps}.")
    return int(inner_steps)
