"""Reward and cost advantages by GAE from one reward critic and a K-headed cost critic (docs/neural.md §critics)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.objectives.value.functional import vec_generalized_advantage_estimate

from torchrl_cmdp.keys import KeyedTensorDictModule
from torchrl_cmdp.utils import as_hyperparameter


class ConstrainedGAE(KeyedTensorDictModule):
    """GAE(γ, λ) for the reward and for each of the ``K`` costs, on a ``[*B, T]`` batch (time last).

    Runs ``critic`` (``state_value[..., 1]``) and ``cost_critic`` (``cost_value[..., K]``) on the root and
    ``"next"`` observations, then TorchRL's ``vec_generalized_advantage_estimate`` once for the reward and once
    for all ``K`` costs at once (``done``/``terminated`` expanded to ``K`` columns; equal to ``K`` separate
    one-column calls, tested). Writes ``advantage``, ``value_target``, ``cost_advantage``, ``cost_value_target``.

    Compute it on the collector's ``[*B, T]`` batch before flattening it (TorchRL's GAE chains the trajectories
    of different envs otherwise).
    """

    @dataclass
    class _AcceptedKeys:
        reward: NestedKey = "reward"
        cost: NestedKey = "cost"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        value: NestedKey = "state_value"
        cost_value: NestedKey = "cost_value"
        advantage: NestedKey = "advantage"
        value_target: NestedKey = "value_target"
        cost_advantage: NestedKey = "cost_advantage"
        cost_value_target: NestedKey = "cost_value_target"

    _output_fields = ("value", "cost_value", "advantage", "value_target", "cost_advantage", "cost_value_target")

    def __init__(
        self,
        critic: TensorDictModuleBase,
        cost_critic: TensorDictModuleBase,
        *,
        gamma: float = 0.99,
        lmbda: float = 0.95,
    ) -> None:
        super().__init__()
        self.critic, self.cost_critic = critic, cost_critic
        self.gamma = float(as_hyperparameter(gamma, "gamma", high=1.0, high_inclusive=True))
        self.lmbda = float(as_hyperparameter(lmbda, "gae lambda", low_inclusive=True, high=1.0, high_inclusive=True))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        nxt = tensordict.get("next")
        for td in (tensordict, nxt):
            self.critic(td)
            self.cost_critic(td)
        value, next_value = tensordict.get(keys.value), nxt.get(keys.value)
        cost_value, next_cost_value = tensordict.get(keys.cost_value), nxt.get(keys.cost_value)
        reward = nxt.get(keys.reward).to(value)
        cost = nxt.get(keys.cost).to(cost_value)
        done, terminated = nxt.get(keys.done), nxt.get(keys.terminated)
        if cost.shape != cost_value.shape:
            raise ValueError(f"cost {tuple(cost.shape)} and cost critic output {tuple(cost_value.shape)} differ.")
        advantage, value_target = vec_generalized_advantage_estimate(
            self.gamma, self.lmbda, value, next_value, reward, done, terminated, time_dim=-2
        )
        K = cost.shape[-1]
        cost_advantage, cost_target = vec_generalized_advantage_estimate(
            self.gamma,
            self.lmbda,
            cost_value,
            next_cost_value,
            cost,
            done.expand(*done.shape[:-1], K),
            terminated.expand(*terminated.shape[:-1], K),
            time_dim=-2,
        )
        tensordict.set(keys.advantage, advantage)
        tensordict.set(keys.value_target, value_target)
        tensordict.set(keys.cost_advantage, cost_advantage)
        tensordict.set(keys.cost_value_target, cost_target)
        return tensordict
