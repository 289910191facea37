"""The regression loss of the reward critic and the K-headed cost critic (docs/neural.md §critics)."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_cmdp.objectives.common import hold_networks, parameters_in, reduce_per_problem
from torchrl_cmdp.utils import check_count


class ConstrainedCriticLoss(LossModule):
    """``loss_critic = mean_i (V(s_i) − V̂_i)²`` and ``loss_cost_critic = Σ_k mean_i (V_{c,k}(s_i) − V̂_{c,k,i})²``
    against the targets :class:`~torchrl_cmdp.estimators.ConstrainedGAE` wrote (``value_target``,
    ``cost_value_target``). Each cost head weighs as much as the reward head. ``reduction="mean"``: each problem's
    mean (the leading ``problem_dims``), the problems summed (docs/conventions.md §seeds); ``"none"``: both per
    sample (``(V − V̂)²`` and ``Σ_k (V_{c,k} − V̂_{c,k})²``). ``functional``: TorchRL's option (``ClipPPOLoss``'s):
    ``True`` holds the critics' parameters apart and puts them in for each call, ``False`` calls the critics as
    they are (the same parameters and numbers, less per-call work; docs/neural.md §speed). A state dict from either
    form loads into the other.
    """

    @dataclass
    class _AcceptedKeys:
        value: NestedKey = "state_value"
        value_target: NestedKey = "value_target"
        cost_value: NestedKey = "cost_value"
        cost_value_target: NestedKey = "cost_value_target"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    critic_network: TensorDictModule
    cost_critic_network: TensorDictModule
    critic_network_params: TensorDictParams
    cost_critic_network_params: TensorDictParams
    target_critic_network_params: TensorDictParams
    target_cost_critic_network_params: TensorDictParams

    def __init__(
        self,
        critic: TensorDictModule,
        cost_critic: TensorDictModule,
        *,
        reduction: str = "mean",
        functional: bool = True,
        problem_dims: int = 0,
    ) -> None:
        super().__init__()
        if reduction not in ("mean", "none"):
            raise ValueError(f"reduction must be 'mean' or 'none', got {reduction!r}.")
        self.reduction = reduction
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)
        hold_networks(self, functional, critic_network=critic, cost_critic_network=cost_critic)
        self._register_load_state_dict_pre_hook(self._keys_of_this_form)

    @property
    def functional(self) -> bool:  # LossModule's: whether the networks are held in functional form
        return self._functional

    def _keys_of_this_form(self, state_dict: dict, prefix: str, *args) -> None:
        """``critic_network_params.<p>`` (functional) ↔ ``critic_network.<p>`` (as it is), and the same for the cost
        critic: a checkpoint of one form resumes in the other."""
        for name in ("critic_network", "cost_critic_network"):
            held, plain = f"{prefix}{name}_params.", f"{prefix}{name}."
            old, new = (plain, held) if self.functional else (held, plain)
            for key in [k for k in state_dict if k.startswith(old)]:
                state_dict[new + key[len(old) :]] = state_dict.pop(key)

    def _call(self, name: str, tensordict: TensorDictBase) -> TensorDictBase:
        with parameters_in(self, name):
            return getattr(self, name)(tensordict)

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = [self.tensor_keys.value_target, self.tensor_keys.cost_value_target]
        return keys + [k for k in (*self.critic_network.in_keys, *self.cost_critic_network.in_keys) if k not in keys]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_critic", "loss_cost_critic"]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        td = tensordict.select(*self.critic_network.in_keys, *self.cost_critic_network.in_keys, strict=False)
        value = self._call("critic_network", td).get(self.tensor_keys.value)
        cost_value = self._call("cost_critic_network", td).get(self.tensor_keys.cost_value)
        target = tensordict.get(self.tensor_keys.value_target).to(value)
        cost_target = tensordict.get(self.tensor_keys.cost_value_target).to(cost_value)
        loss = (value - target).pow(2)[..., 0]
        cost_loss = (cost_value - cost_target).pow(2).sum(-1)
        if self.reduction == "mean" and self.problem_dims == 0:
            loss, cost_loss = loss.mean(), cost_loss.mean()
        elif self.reduction == "mean":
            n = self.problem_dims
            loss, cost_loss = (reduce_per_problem(x, "mean", None, n).sum() for x in (loss, cost_loss))
        return TensorDict(loss_critic=loss, loss_cost_critic=cost_loss, batch_size=[])
