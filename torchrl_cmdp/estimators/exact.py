"""Model-based estimation: the exact Q, V and J of the current policies (docs/reference.md §3, model-based)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.envs.tabular import TabularCMDP
from torchrl_cmdp.exact.evaluation import PolicyEvaluator
from torchrl_cmdp.keys import KeyedModule


class TabularEstimator(KeyedModule):
    """Base class: reads the policies ``probs [*B, S, A]`` from a TensorDict ``[*B]`` and writes their reward and
    constraint estimates into it (TensorDict in, the same TensorDict out, as TorchRL modules do).

    The outputs are ``q_reward [*B, S, A]``, ``q_cost [*B, S, A, K]``, ``v_reward [*B, S]``,
    ``v_cost [*B, S, K]``, ``j_reward [*B]`` and ``j_cost [*B, K]`` under the names in ``tensor_keys``.
    ``is_exact`` says whether the estimates are the true values (the trainer then logs them as the metrics
    instead of evaluating the policy a second time).
    """

    @dataclass
    class _AcceptedKeys:
        probs: NestedKey = "probs"
        q_reward: NestedKey = "q_reward"
        q_cost: NestedKey = "q_cost"
        v_reward: NestedKey = "v_reward"
        v_cost: NestedKey = "v_cost"
        j_reward: NestedKey = "j_reward"
        j_cost: NestedKey = "j_cost"
        state_occupancy: NestedKey = "state_occupancy"

    _output_fields = ("q_reward", "q_cost", "v_reward", "v_cost", "j_reward", "j_cost", "state_occupancy")
    is_exact: bool = False
    #: whether ``state_dict`` captures every random stream (a checkpoint then resumes the run exactly)
    resumable: bool = True

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        values = self.estimate(tensordict.get(self.tensor_keys.probs))
        return tensordict.update({getattr(self.tensor_keys, name): v for name, v in values.items()})

    def estimate(self, probs: torch.Tensor) -> TensorDict:
        """The estimates of ``probs`` under their default names (:meth:`forward` writes them under
        ``tensor_keys``)."""
        raise NotImplementedError


class ExactEstimator(TabularEstimator):
    """``Q = r + γ P (I − γ P_π)⁻¹ r_π`` for the reward and each constraint, batched (docs/reference.md §1, §3).

    Args:
        model: the known CMDP.
        occupancy: also return ``state_occupancy`` (normalised ``d^π``), for sMDPO's ``d^π`` weighting.
    """

    is_exact = True

    def __init__(self, model: TabularCMDP, occupancy: bool = False) -> None:
        super().__init__()
        self.model = model
        self.occupancy = occupancy
        self.evaluator = PolicyEvaluator(model)

    def estimate(self, probs: torch.Tensor) -> TensorDict:
        return self.evaluator(probs, occupancy=self.occupancy)
