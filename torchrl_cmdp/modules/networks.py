"""Neural actors and critics, optionally with one independent network per problem (seed) stacked in a batch.

A run of ``P`` seeds on a torch-native env of batch ``[P, N]`` keeps one network per seed as stacked
parameters (``weight[P, in, out]``): layer ``j`` maps ``x[P, ..., in]`` to ``x[P, ..., in] @ W_j[p] + b_j[p]``
for every ``p`` at once (a batched matmul, what ``torch.vmap`` of a per-seed ``nn.Linear`` computes), so the
seeds train as one program and never mix (docs/neural.md §seeds). Each seed's parameters are drawn from its own
generator, so a seed's initial networks do not depend on the other seeds of the batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor
from torch import nn
from torchrl.data import Bounded, Categorical, OneHot, TensorSpec
from torchrl.modules import OneHotCategorical, ProbabilisticActor, TanhNormal

from torchrl_cmdp.modules.tensor_output import TensorOutputModule
from torchrl_cmdp.utils import as_hyperparameter, check_count

_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}


class ProblemLinear(nn.Module):
    """``P`` independent affine maps: ``y[p] = x[p] @ W[p] + b[p]`` for ``x[P, ..., in]``.

    Initialised as ``nn.Linear`` (uniform in ``±1/√in``), each problem from its own generator. With ``members > 1``
    the problems are ``seeds × members`` (seed-major) and the parameters are kept as ``weight[seeds, members, in,
    out]``: an optimiser's per-seed step and clipping see one seed's members together (a twin critic).
    """

    def __init__(
        self, in_features: int, out_features: int, generators: Sequence[torch.Generator], members: int = 1
    ) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        weight = torch.stack([torch.rand(in_features, out_features, generator=g) for g in generators])
        bias = torch.stack([torch.rand(out_features, generator=g) for g in generators])
        if members > 1:
            weight, bias = weight.unflatten(0, (-1, members)), bias.unflatten(0, (-1, members))
        self.weight = nn.Parameter(weight.mul_(2 * bound).sub_(bound))
        self.bias = nn.Parameter(bias.mul_(2 * bound).sub_(bound))

    @property
    def n_problems(self) -> int:
        return self.weight.shape[:-2].numel()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        P = self.n_problems
        if x.shape[0] != P:
            raise ValueError(f"ProblemLinear expects inputs led by its {P} problems, got shape {tuple(x.shape)}.")
        flat = x.reshape(P, -1, x.shape[-1])
        weight, bias = self.weight.reshape(P, *self.weight.shape[-2:]), self.bias.reshape(P, self.bias.shape[-1])
        if weight.shape[-1] == 1:  # one output: torch's kernel for a batch of one differs in the last bits from the
            # batched one, so a seed alone would not match itself in a batch; two columns take the batched kernel
            weight, bias = nn.functional.pad(weight, (0, 1)), nn.functional.pad(bias, (0, 1))
        out = torch.baddbmm(bias.unsqueeze(1), flat, weight)[..., : self.weight.shape[-1]]
        return out.reshape(*x.shape[:-1], out.shape[-1])


def make_mlp(
    in_features: int,
    out_features: int,
    num_cells: Sequence[int] = (64, 64),
    activation: str = "tanh",
    seeds: Sequence[int] | None = None,
    stream: int = 0,
    members: int = 1,
) -> nn.Sequential:
    """An MLP; with ``seeds`` one stacked network per seed (inputs ``[P, ..., in]``), else a plain one.

    A stacked network draws seed ``s``'s parameters from a generator seeded by ``(s, stream)`` (give each
    network of a run its own ``stream``); a plain one from ``torch``'s global generator (seed it first).
    ``members > 1`` (with ``seeds``): ``members`` independent networks per seed stacked seed-major (``P·members``
    problems, inputs ``[P·members, ..., in]``, parameters ``[P, members, ...]``), member ``j`` of seed ``s`` from
    ``(s, stream + 1000·j)``.
    """
    if activation not in _ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}.")
    sizes = [check_count(in_features, "in_features"), *(check_count(c, "num_cells") for c in num_cells)]
    sizes.append(check_count(out_features, "out_features"))
    if members > 1 and seeds is None:
        raise ValueError("make_mlp: members > 1 needs seeds (the members are stacked like the seeds).")
    generators = None
    if seeds is not None:
        generators = [
            torch.Generator().manual_seed(_stream_seed(s, stream + 1000 * j)) for s in seeds for j in range(members)
        ]
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(n_in, n_out) if generators is None else ProblemLinear(n_in, n_out, generators, members))
        if i < len(sizes) - 2:
            layers.append(_ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


def _stream_seed(seed: int, stream: int) -> int:
    """A generator seed for network ``stream`` of run ``seed`` (deterministic across processes)."""
    return (int(seed) * 1_000_003 + int(stream) * 7_919) % (2**63 - 1)


class StateIndependentScale(nn.Module):
    """``loc → (loc, σ)`` with a learned ``log σ`` per action dimension (and per problem when batched)."""

    def __init__(self, action_dim: int, n_problems: int | None = None, init_log_std: float = 0.0) -> None:
        super().__init__()
        shape = (action_dim,) if n_problems is None else (n_problems, action_dim)
        self.log_std = nn.Parameter(torch.full(shape, float(init_log_std)))
        self.batched = n_problems is not None

    def forward(self, loc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        log_std = self.log_std
        if self.batched:
            log_std = log_std.reshape(log_std.shape[0], *([1] * (loc.ndim - 2)), log_std.shape[-1])
        return loc, log_std.exp().expand_as(loc)


def make_actor(
    observation_dim: int,
    action_spec: TensorSpec,
    *,
    num_cells: Sequence[int],
    activation: str,
    distribution: str,
    seeds: Sequence[int] | None = None,
    observation_key: str = "observation",
    init_std: float = 1.0,
) -> ProbabilisticActor:
    """A stochastic MLP actor for ``action_spec`` that writes ``action`` and ``action_log_prob``.

    * ``Categorical`` spec → ``torch.distributions.Categorical`` (index actions);
      ``OneHot`` spec (``GymEnv``'s default) → TorchRL's ``OneHotCategorical``;
    * ``Bounded`` continuous spec → ``distribution="normal"`` (the recipe's default: a Gaussian with a
      state-independent learned σ, OmniSafe's; MuJoCo clamps the control it applies, a reward's ``‖a‖²`` charge
      sees the action as sent) or ``"tanh_normal"`` (TorchRL's ``TanhNormal`` on
      the bounds, the state-dependent scale of TorchRL's PPO recipe).

    ``init_std`` is the Gaussian's initial σ: ``log σ = log init_std`` for ``"normal"`` (1: OmniSafe's
    ``log σ = 0``), the scale at a zero network output (TensorDict's ``biased_softplus``) for ``"tanh_normal"``.
    On tasks whose reward charges ``‖a‖²`` it sets the first policy's per-step reward (docs/neural.md §envs, Ant).
    """
    init_std = float(as_hyperparameter(init_std, "network.init_std"))
    n_problems = None if seeds is None else len(seeds)
    if isinstance(action_spec, (Categorical, OneHot)):
        n = action_spec.space.n
        net = make_mlp(observation_dim, n, num_cells, activation, seeds)
        module = TensorOutputModule(net, in_keys=[observation_key], out_keys=["logits"])
        dist_class = OneHotCategorical if isinstance(action_spec, OneHot) else torch.distributions.Categorical
        return ProbabilisticActor(
            module, in_keys=["logits"], spec=action_spec, distribution_class=dist_class, return_log_prob=True
        )
    if not isinstance(action_spec, Bounded):
        raise ValueError(f"the actor needs a Categorical, OneHot or Bounded action spec, got {type(action_spec)}.")
    action_dim = action_spec.shape[-1]
    if distribution == "tanh_normal":
        net = nn.Sequential(
            make_mlp(observation_dim, 2 * action_dim, num_cells, activation, seeds),
            NormalParamExtractor(scale_mapping=f"biased_softplus_{init_std}"),
        )
        dist_class = TanhNormal
        low, high = action_spec.space.low.reshape(-1, action_dim)[0], action_spec.space.high.reshape(-1, action_dim)[0]
        dist_kwargs = {"low": low, "high": high}
    elif distribution == "normal":
        net = nn.Sequential(
            make_mlp(observation_dim, action_dim, num_cells, activation, seeds),
            StateIndependentScale(action_dim, n_problems, init_log_std=math.log(init_std)),
        )
        dist_class, dist_kwargs = _IndependentNormal, {}
    else:
        raise ValueError(f"distribution must be 'tanh_normal' or 'normal', got {distribution!r}.")
    module = TensorOutputModule(net, in_keys=[observation_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=dist_class,
        distribution_kwargs=dist_kwargs,
        return_log_prob=True,
    )


class _IndependentNormal(torch.distributions.Independent):
    """A diagonal Gaussian over the last dim (``log_prob`` sums over the action dims)."""

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor) -> None:
        super().__init__(torch.distributions.Normal(loc, scale), 1)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mean


def make_critic(
    observation_dim: int,
    n_outputs: int,
    out_key: str,
    *,
    num_cells: Sequence[int],
    activation: str,
    seeds: Sequence[int] | None = None,
    stream: int = 1,
    observation_key: str = "observation",
) -> TensorOutputModule:
    """A value network writing ``out_key[..., n_outputs]`` (1 for the reward critic, ``K`` for the cost critic)."""
    net = make_mlp(observation_dim, n_outputs, num_cells, activation, seeds, stream)
    return TensorOutputModule(net, in_keys=[observation_key], out_keys=[out_key])


class StateActionValue(nn.Module):
    """``Q_j(s, a)[..., n_outputs]`` for ``j < members`` independent networks per seed, all seeds and members in one
    batched matmul per layer: inputs ``observation[P, *B, d_s]``, ``action[P, *B, d_a]`` → ``[P, *B, members,
    n_outputs]`` (a twin critic: ``members = 2``; the cost critic: ``n_outputs = K``; docs/off_policy.md §critics).
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        n_outputs: int,
        *,
        members: int,
        num_cells: Sequence[int],
        activation: str,
        seeds: Sequence[int],
        stream: int,
    ) -> None:
        super().__init__()
        self.members, self.n_problems = check_count(members, "members"), len(seeds)
        self.net = make_mlp(observation_dim + action_dim, n_outputs, num_cells, activation, seeds, stream, members)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([observation, action.to(observation.dtype)], -1)
        P, n = self.n_problems, self.members
        if x.shape[0] != P:
            raise ValueError(f"StateActionValue expects inputs led by its {P} seeds, got shape {tuple(x.shape)}.")
        stacked = x.unsqueeze(1).expand(P, n, *x.shape[1:]).reshape(P * n, *x.shape[1:])
        out = self.net(stacked)
        return out.reshape(P, n, *out.shape[1:]).movedim(1, -2)


def make_qvalue(
    observation_dim: int,
    action_dim: int,
    n_outputs: int,
    out_key: str,
    *,
    members: int,
    num_cells: Sequence[int],
    activation: str,
    seeds: Sequence[int],
    stream: int,
    observation_key: str = "observation",
) -> TensorOutputModule:
    """A :class:`StateActionValue` reading ``observation_key`` and ``action``, writing ``out_key[P, *B, members,
    n_outputs]``."""
    net = StateActionValue(
        observation_dim, action_dim, n_outputs, members=members, num_cells=num_cells, activation=activation,
        seeds=seeds, stream=stream,
    )  # fmt: skip
    return TensorOutputModule(net, in_keys=[observation_key, "action"], out_keys=[out_key])
