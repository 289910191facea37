"""The soft actor-critic loss of a constrained problem, one independent problem per seed (docs/off_policy.md §loss).

TorchRL's ``SACLoss`` is the model: twin reward critics with target copies moved by TorchRL's ``SoftUpdate``, the
reparameterised actor loss, the entropy temperature. It is not used as it is because it keeps one ``log α`` for
the whole batch (the seeds would share a temperature), has no slot for ``λ·Q_c`` in the actor loss, and a cost
critic trained as its reward critic would carry the entropy bonus in its target (docs/off_policy.md §why).
"""

from __future__ import annotations

import contextlib
import copy
import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import TanhNormal
from torchrl.objectives import LossModule

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.streams import ProblemNoise
from torchrl_cmdp.utils import as_hyperparameter


class SACLagrangianLoss(LossModule):
    """Per seed ``p`` (the leading dim of every input, ``[P, B]`` transitions), with ``a' ~ π(·|s')`` and ``a ~
    π(·|s)`` reparameterised from the seed's own noise stream (:class:`~torchrl_cmdp.streams.ProblemNoise`):

    * ``loss_qvalue = Σ_j mean_i (Q_j(s, a) − y)²``, ``y = r + γ (1 − terminated) (min_j Q'_j(s', a') − α log
      π(a'|s'))``;
    * ``loss_cost_qvalue = Σ_j Σ_k mean_i (Q_{c,j,k}(s, a) − y_{c,k})²``, ``y_c = c + γ_c (1 − terminated)
      mean_j Q'_{c,j}(s', a')`` (no entropy term: the cost is what the constraint counts);
    * ``loss_actor = mean_i [α log π(a|s) − min_j Q_j(s, a) − Σ_k λ_k σ_k mean_j Q_{c,j,k}(s, a)] / s_λ``, with the
      critics held fixed, ``σ_k = −1`` for a cost and ``+1`` for a utility, ``s_λ = 1 + Σ_k λ_k`` (``rescale``,
      OmniSafe's) or 1 (``cost_action_value [P, K]``: the batch's mean ``Q_c(s, a)``, what a ``q_cost`` dual reads);
    * ``loss_alpha = −log α · mean_i (log π(a|s) + H̄)`` (``auto_alpha``; per seed, ``H̄ = −dim(A)``), else 0.

    ``Q'`` are the target copies (``target_qvalue_network_params``, ``target_cost_qvalue_network_params``), moved by
    TorchRL's ``SoftUpdate`` on this loss. Every loss is ``[P]``: each seed's mean, summed over seeds when stepped
    (docs/conventions.md §seeds), so one seed's gradient is that of a run of its own.

    Args:
        actor: a ``ProbabilisticActor`` with TorchRL's ``TanhNormal`` over stacked per-seed networks
            (:func:`~torchrl_cmdp.modules.networks.make_actor` with ``distribution="tanh_normal"``).
        qvalue: a :func:`~torchrl_cmdp.modules.networks.make_qvalue` critic of the reward (``[P, B, members, 1]``).
        cost_qvalue: the same on the ``K`` costs (``[P, B, members, K]``).
        constraints: the constraints (their senses give ``σ``).
        gamma: the reward discount ``γ ∈ (0, 1)``; ``cost_gamma``: the costs' (default ``γ``).
        alpha: the initial temperature ``α > 0``; ``auto_alpha``: learn ``log α`` per seed (else fixed, OmniSafe's).
        rescale: divide the actor loss by ``1 + Σλ`` (OmniSafe's ``SACLag``).
        noise: the per-seed noise streams (the update reseeds them each iteration).
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = "observation"
        action: NestedKey = "action"
        reward: NestedKey = ("next", "reward")
        cost: NestedKey = ("next", "cost")
        terminated: NestedKey = ("next", "terminated")
        next_observation: NestedKey = ("next", "observation")
        lagrange_multiplier: NestedKey = "lagrange_multiplier"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = [
        "loss_qvalue", "loss_cost_qvalue", "loss_actor", "loss_alpha", "alpha", "actor_entropy", "cost_action_value"
    ]  # fmt: skip

    def __init__(
        self,
        actor: ProbabilisticTensorDictSequential,
        qvalue: TensorDictModule,
        cost_qvalue: TensorDictModule,
        constraints: ConstraintSet,
        *,
        gamma: float,
        cost_gamma: float | None = None,
        alpha: float = 0.2,
        auto_alpha: bool = False,
        rescale: bool = True,
        noise: ProblemNoise,
    ) -> None:
        super().__init__()
        build = actor.module[-1]  # the probabilistic module: its distribution and the action box
        if getattr(build, "distribution_class", None) is not TanhNormal:
            raise ValueError("SACLagrangianLoss needs a tanh-Gaussian actor (network.distribution=tanh_normal).")
        self.actor_network = actor
        kwargs = build.distribution_kwargs
        self.register_buffer("_low", torch.as_tensor(kwargs["low"]).clone())
        self.register_buffer("_high", torch.as_tensor(kwargs["high"]).clone())
        self.constraints = constraints
        self.gamma = float(as_hyperparameter(gamma, "gamma", high=1.0))
        self.cost_gamma = self.gamma if cost_gamma is None else float(as_hyperparameter(cost_gamma, "cost_gamma"))
        self.rescale, self.auto_alpha = bool(rescale), bool(auto_alpha)
        self.noise = noise
        n_seeds = noise.rng_states.shape[0]
        log_alpha = torch.full((n_seeds,), math.log(float(as_hyperparameter(alpha, "alpha"))))
        self.log_alpha = nn.Parameter(log_alpha, requires_grad=self.auto_alpha)
        for name, network in (("qvalue_network", qvalue), ("cost_qvalue_network", cost_qvalue)):
            target = copy.deepcopy(network).requires_grad_(False)
            setattr(self, name, network)
            setattr(self, f"target_{name}", target)
            # TorchRL's SoftUpdate pairs target_<name>_params with <name>_params (the networks' own tensors)
            setattr(self, f"{name}_params", TensorDictParams(TensorDict.from_module(network), no_convert=True))
            setattr(self, f"target_{name}_params", TensorDictParams(TensorDict.from_module(target), no_convert=True))
            self._has_update_associated[name] = False  # LossModule's record: set once a SoftUpdate holds the loss

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = self.tensor_keys
        return [keys.observation, keys.action, keys.reward, keys.cost, keys.terminated, keys.next_observation]

    def actor_parameters(self) -> list[nn.Parameter]:
        return list(self.actor_network.parameters())

    def critic_parameters(self) -> list[nn.Parameter]:
        return [*self.qvalue_network.parameters(), *self.cost_qvalue_network.parameters()]

    def _sample(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``a ~ π(·|s)`` reparameterised from each seed's stream, and ``log π(a|s)``: with ``(μ, σ)`` the actor's
        network, ``u = μ + σ ε``, ``a = m + h tanh(u)`` (``m``, ``h``: the action box's centre and half-width) and
        ``log π(a|s) = Σ_i [log N(u_i; μ_i, σ_i) − log(1 − tanh² u_i) − log h_i]``, the squash's correction in its
        stable form ``log(1 − tanh² u) = 2 (log 2 − u − softplus(−2u))``. This is the density of TorchRL's
        ``TanhNormal`` (what the actor samples when it collects), computed from ``u`` rather than by inverting the
        action with ``atanh``, which loses precision where ``|a|`` nears the bounds."""
        loc, scale = self.actor_network.module[0].module(observation)  # the actor's (μ, σ) network, on tensors
        noise = self.noise.normal(loc.shape[1:], loc.dtype)
        u = loc + scale * noise
        low, half = self._low, (self._high - self._low) / 2
        action = low + half * (torch.tanh(u) + 1)
        squash = 2 * (math.log(2.0) - u - nn.functional.softplus(-2 * u))
        log_normal = -0.5 * noise.pow(2) - scale.log() - 0.5 * math.log(2 * math.pi)
        return action, (log_normal - squash - half.log()).sum(-1)

    def _values(self, network: TensorDictModule, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``[P, *B, members, n]``: the critic's network on tensors (the loss's inputs are read by its own keys)."""
        return network.module(observation, action)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Every loss of the batch: :meth:`critic_losses` and :meth:`actor_losses` on the same critics (TorchRL's
        one-call form; an update that steps the critics before the actor, OmniSafe's order, calls the two apart)."""
        return self.critic_losses(tensordict).update(self.actor_losses(tensordict))

    def critic_losses(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_qvalue``, ``loss_cost_qvalue`` ``[P]`` against targets from ``a' ~ π(·|s')`` and the copies."""
        keys = self.tensor_keys
        observation, action = tensordict.get(keys.observation), tensordict.get(keys.action)
        with torch.no_grad():
            next_observation = tensordict.get(keys.next_observation)
            next_action, next_log_prob = self._sample(next_observation)
            live = 1.0 - tensordict.get(keys.terminated).to(observation.dtype)  # [P, B, 1]
            next_q = self._values(self.target_qvalue_network, next_observation, next_action).amin(-2)
            soft = next_q - self._per_sample(self.log_alpha.exp(), next_log_prob).unsqueeze(-1)
            y = tensordict.get(keys.reward).to(observation) + self.gamma * live * soft
            next_qc = self._values(self.target_cost_qvalue_network, next_observation, next_action).mean(-2)
            y_c = tensordict.get(keys.cost).to(observation) + self.cost_gamma * live * next_qc
        q = self._values(self.qvalue_network, observation, action)  # [P, B, members, 1]
        qc = self._values(self.cost_qvalue_network, observation, action)  # [P, B, members, K]
        return TensorDict(
            loss_qvalue=(q - y.unsqueeze(-2)).pow(2).sum((-2, -1)).flatten(1).mean(-1),
            loss_cost_qvalue=(qc - y_c.unsqueeze(-2)).pow(2).sum((-2, -1)).flatten(1).mean(-1),
            batch_size=observation.shape[:1],
        )

    def actor_losses(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_actor`` and ``loss_alpha`` ``[P]`` (with ``alpha`` and ``actor_entropy``, ``−mean log π(a|s)``:
        TorchRL's ``entropy``) from ``a ~ π(·|s)`` through the critics held fixed, with each sample's ``λ`` from
        ``lagrange_multiplier [P, B, K]``."""
        keys = self.tensor_keys
        observation = tensordict.get(keys.observation)
        alpha = self.log_alpha.detach().exp()  # [P]
        action, log_prob = self._sample(observation)
        with _fixed(self.qvalue_network, self.cost_qvalue_network):
            q = self._values(self.qvalue_network, observation, action).amin(-2)[..., 0]
            qc = self._values(self.cost_qvalue_network, observation, action).mean(-2)
        lam = tensordict.get(keys.lagrange_multiplier).to(observation)  # [P, *B, K]: each sample's λ
        objective = self.constraints.lagrangian(q, qc, lam) - self._per_sample(alpha, log_prob)
        if self.rescale:
            objective = objective / (1.0 + lam.sum(-1))
        entropy = -log_prob.detach().flatten(1).mean(-1)
        if self.auto_alpha:  # TorchRL's: −log α (log π + H̄), H̄ = −dim(A)
            loss_alpha = -self.log_alpha * (-float(action.shape[-1]) - entropy)
        else:
            loss_alpha = torch.zeros_like(entropy)
        return TensorDict(
            loss_actor=-objective.flatten(1).mean(-1), loss_alpha=loss_alpha, alpha=alpha, actor_entropy=entropy,
            cost_action_value=qc.detach().flatten(1, -2).mean(1), batch_size=observation.shape[:1],
        )  # fmt: skip

    @staticmethod
    def _per_sample(per_seed: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """``per_seed [P]`` broadcast against ``like [P, *B]`` and multiplied."""
        return per_seed.detach().reshape(-1, *([1] * (like.ndim - 1))) * like


@contextlib.contextmanager
def _fixed(*networks: nn.Module):
    """The networks' parameters out of the graph inside (the actor's loss does not train the critics)."""
    params = [p for network in networks for p in network.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)
