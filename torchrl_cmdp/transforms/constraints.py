"""Transforms that add a ``cost`` entry (``[..., K]``), one column per constraint signal (docs/algorithms.md).

The entry sits in the reward spec, beside ``reward`` (docs/conventions.md §cost entries): it only exists under
``"next"``,
needs no reset placeholder, and ``RewardSum()`` turns it into an ``episode_cost``. Put transforms that read
``parent.reward_key`` (a single key) before this one.

A signal declares the keys it reads: ``in_keys`` are taken from the step's ``"next"`` data when there (the next
observation, an ``info`` entry such as ``info_x_velocity``) and otherwise from the root (the ``action``);
``root_keys`` always from the root, the state the action was taken in. So a signal may be any ``c(s, a, s')``:
:class:`TabularCost` is the ``c(s, a)`` of a tabular CMDP.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_cmdp.constraints import Constraint, ConstraintSet, Sense


class ConstraintSignal(nn.Module):
    """One constraint: a per-step signal of its ``in_keys`` then ``root_keys`` (``[..., D] -> [...]``) and its
    declaration."""

    constraint: Constraint
    in_keys: tuple[NestedKey, ...] = ("observation",)
    root_keys: tuple[NestedKey, ...] = ()

    def forward(self, *values: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError


class PositionBands(ConstraintSignal):
    """The cart must avoid position bands ``[low_j, high_j]`` (edges included).

    ``sense="utility"``: ``c = 0`` inside a band, else 1 (the reference code's ``c1``, ``J ≥ b``);
    ``sense="cost"``: ``c = 1`` inside a band, else 0 (an indicator cost, ``J ≤ d``).
    """

    SEED_BANDS = ((-2.4, -2.2), (-1.3, -1.1), (1.1, 1.3), (2.2, 2.4))

    def __init__(
        self,
        threshold: float,
        sense: Sense = "utility",
        bands: Sequence[tuple[float, float]] = SEED_BANDS,
        index: int = 0,
        name: str = "position",
    ) -> None:
        super().__init__()
        bands = [tuple(map(float, b)) for b in bands]
        for low, high in bands:
            if not low <= high:
                raise ValueError(f"{name}: every band needs low <= high, got ({low}, {high}).")
        self.register_buffer("bands", torch.tensor(bands, dtype=torch.float64).reshape(-1, 2))
        self.index = index
        self.constraint = Constraint(threshold, sense, name)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        x = observation[..., self.index : self.index + 1].to(torch.float64)
        inside = ((x >= self.bands[:, 0]) & (x <= self.bands[:, 1])).any(-1)
        return inside if self.constraint.sense == "cost" else ~inside


class PoleAngle(ConstraintSignal):
    """The pole must stay within ``max_degrees`` of upright (``|θ| ≤ limit`` is allowed, edge included).

    ``sense="utility"``: ``c = 1`` within the limit (the reference code's ``c2``); ``sense="cost"``: ``c = 1`` beyond
    it.
    """

    def __init__(
        self, threshold: float, sense: Sense = "utility", max_degrees: float = 4.0, index: int = 2, name: str = "angle"
    ) -> None:
        super().__init__()
        if not 0.0 < max_degrees < 180.0:
            raise ValueError(f"{name}: max_degrees must be in (0, 180), got {max_degrees}.")
        self.limit = math.radians(max_degrees)
        self.index = index
        self.constraint = Constraint(threshold, sense, name)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        within = observation[..., self.index].to(torch.float64).abs() <= self.limit
        return ~within if self.constraint.sense == "cost" else within


class ConstraintTransform(Transform):
    """Writes ``cost[..., K]`` (float), one column per :class:`ConstraintSignal`.

    ``transform.constraints`` is the :class:`~torchrl_cmdp.constraints.ConstraintSet` the rest of the package
    reads thresholds and senses from.

    Args:
        signals: the constraints, in column order.
        out_key: the cost key (registered in the reward spec).
    """

    def __init__(
        self,
        signals: Sequence[ConstraintSignal],
        out_key: NestedKey = "cost",
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if not signals:
            raise ValueError("ConstraintTransform needs at least one constraint signal.")
        in_keys = list(dict.fromkeys(k for s in signals for k in (*s.in_keys, *s.root_keys)))
        super().__init__(in_keys=in_keys, out_keys=[out_key])
        self.signals = nn.ModuleList(signals)
        self.constraints = ConstraintSet(s.constraint for s in signals)
        self.dtype = dtype

    def costs(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> torch.Tensor:
        """The ``[..., K]`` costs of the transitions ``tensordict → next_tensordict``."""
        columns = []
        for signal in self.signals:
            values = [next_tensordict.get(k, None) for k in signal.in_keys]
            values = [tensordict.get(k) if v is None else v for k, v in zip(signal.in_keys, values, strict=True)]
            columns.append(signal(*values, *(tensordict.get(k) for k in signal.root_keys)))
        return torch.stack(columns, -1).to(self.dtype)

    @property
    def takes_over(self) -> bool:
        """Whether a signal reads the output key itself (a cost the env already writes, e.g. TorchRL's
        ``SafetyGymnasiumWrapper``'s ``cost``): the transform then replaces that entry by its ``[..., K]`` one."""
        return self.out_keys[0] in self.in_keys

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_size != next_tensordict.batch_size:  # after a BatchSizeTransform the root step data
            tensordict = tensordict.reshape(next_tensordict.batch_size)  # is the base env's (flat) batch
        next_tensordict.set(self.out_keys[0], self.costs(tensordict, next_tensordict))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if self.takes_over:  # the env's cost at reset is not a step's cost: the cost entry lives under "next" only
            tensordict_reset = tensordict_reset.exclude(self.out_keys[0])
        return tensordict_reset

    def transform_output_spec(self, output_spec: Composite) -> Composite:
        """Declare ``cost[..., K]`` in the reward spec; an entry of that name the env already declares is an
        error naming it, unless a signal reads it (:attr:`takes_over`)."""
        key = self.out_keys[0]
        for group in ("full_observation_spec", "full_reward_spec"):
            spec = output_spec[group]
            if key in spec.keys(True, True):
                if not self.takes_over:
                    raise ValueError(
                        f"the env already has an entry {key!r} ({group}, shape {tuple(spec[key].shape)}), the key "
                        f"ConstraintTransform writes its cost [..., K] to: read the env's value with "
                        f"InfoCost({key!r}, budget) (the transform then replaces it), read info entries under their "
                        "own names (make_gym_cmdp writes info_<key>), or give the transform another out_key."
                    )
                del spec[key]
        return super().transform_output_spec(output_spec)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Offline relabelling of stored transitions (writes ``("next", cost)``)."""
        self._step(tensordict, tensordict.get("next"))
        return tensordict

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        reward_spec[self.out_keys[0]] = Unbounded(
            shape=(*reward_spec.shape, len(self.signals)), dtype=self.dtype, device=reward_spec.device
        )
        return reward_spec


class SpeedLimit(ConstraintSignal):
    """``c = 1[v > v_max]`` with ``v`` the x velocity (``in_keys = ("info_x_velocity",)``, gymnasium's
    ``info["x_velocity"]`` as ``make_gym_cmdp`` reads it) or, with ``planar=True``, the speed in the x-y plane
    ``√(v_x² + v_y²)`` (Ant, Humanoid): Safety-Gymnasium's velocity cost (docs/neural.md)."""

    def __init__(self, v_max: float, budget: float, planar: bool = False, name: str = "velocity") -> None:
        super().__init__()
        if not v_max >= 0:
            raise ValueError(f"{name}: the velocity threshold must be >= 0, got {v_max}.")
        if not budget >= 0:
            raise ValueError(f"{name}: the budget must be >= 0, got {budget}.")
        self.v_max, self.planar = float(v_max), bool(planar)
        self.in_keys = ("info_x_velocity", "info_y_velocity") if planar else ("info_x_velocity",)
        self.constraint = Constraint(budget, "cost", name)

    def forward(self, x_velocity: torch.Tensor, y_velocity: torch.Tensor | None = None) -> torch.Tensor:
        speed = torch.hypot(x_velocity, y_velocity) if self.planar else x_velocity
        return speed.to(torch.float64) > self.v_max


class ControlEffort(ConstraintSignal):
    """``c = 1[‖a‖² > threshold]``: a budget on the steps with a large control effort (reads the ``action``)."""

    in_keys = ("action",)

    def __init__(self, threshold: float, budget: float, name: str = "effort") -> None:
        super().__init__()
        if not threshold >= 0:
            raise ValueError(f"{name}: the effort threshold must be >= 0, got {threshold}.")
        if not budget >= 0:
            raise ValueError(f"{name}: the budget must be >= 0, got {budget}.")
        self.threshold = float(threshold)
        self.constraint = Constraint(budget, "cost", name)

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        return action.to(torch.float64).pow(2).sum(-1) > self.threshold


class InfoCost(ConstraintSignal):
    """The cost an env reports itself, read from its entry ``key`` (``make_gym_cmdp`` writes ``info["cost"]`` as
    ``info_cost``; TorchRL's ``SafetyGymnasiumWrapper`` writes ``cost``): ``c_t = value`` as float, with its
    declaration (docs/neural.md §bring your own env).

    Args:
        key: the entry to read (from the step's ``"next"``).
        budget: the threshold: ``E[Σ_t c_t] ≤ budget`` (``sense="cost"``) or ``≥`` (``sense="utility"``).
        sense: ``"cost"`` (default, the safe-RL convention) or ``"utility"`` (the paper's).
        name: the constraint's name (default: ``key``).
    """

    def __init__(self, key: NestedKey, budget: float, sense: Sense = "cost", name: str | None = None) -> None:
        super().__init__()
        self.in_keys = (key,)
        self.constraint = Constraint(float(budget), sense, name or (key if isinstance(key, str) else "_".join(key)))

    def forward(self, value: torch.Tensor) -> torch.Tensor:
        return value.to(torch.float64)


class TabularCost(ConstraintSignal):
    """``c(s, a)`` of a tabular CMDP: ``table[s, a]`` at the state ``s`` the action ``a`` was taken in."""

    in_keys = ()
    root_keys = ("observation", "action")

    def __init__(self, table: torch.Tensor, constraint: Constraint) -> None:
        super().__init__()
        if table.ndim != 2:
            raise ValueError(f"a tabular cost needs a table [S, A], got shape {tuple(table.shape)}.")
        self.register_buffer("table", table.to(torch.float64))
        self.constraint = constraint

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.table[observation.long(), action.long().reshape(observation.shape)]


def tabular_constraints(
    cost: torch.Tensor, constraints: ConstraintSet, dtype: torch.dtype = torch.float32
) -> ConstraintTransform:
    """The ``cost[S, A, K]`` of a tabular CMDP as a :class:`ConstraintTransform`, one :class:`TabularCost` per
    declared constraint (docs/reference.md §2)."""
    if cost.ndim != 3 or cost.shape[-1] != len(constraints):
        raise ValueError(
            f"cost must have shape [S, A, {len(constraints)}] (one slice per constraint), got {tuple(cost.shape)}."
        )
    return ConstraintTransform([TabularCost(cost[..., k], c) for k, c in enumerate(constraints)], dtype=dtype)


#: The reference code's CartPole constraints by name: utility thresholds b (docs/reference.md §4) and, for the
#: indicator-cost form,
#: the budgets d that the utility thresholds leave to an episode that survives all 200 steps:
#: Σ_t γ^t = 86.60 at γ = 0.99, so J_c1 ≥ 79 ⇔ cost1 ≤ 7.6 and J_c2 ≥ 80 ⇔ cost2 ≤ 6.6 there.
CARTPOLE_CONSTRAINTS = {
    "position": (PositionBands, 79.0, 7.6),
    "angle": (PoleAngle, 80.0, 6.6),
}


def cartpole_constraints(
    names: Sequence[str] = ("position", "angle"),
    form: Sense = "utility",
    thresholds: Sequence[float] | None = None,
    dtype: torch.dtype = torch.float32,
) -> ConstraintTransform:
    """The reference code's CartPole constraints as a :class:`ConstraintTransform` (docs/reference.md §4).

    Args:
        names: which constraints, among ``"position"`` (the four bands) and ``"angle"`` (``|θ| ≤ 4°``).
        form: ``"utility"`` (the reference code's, ``J ≥ b`` with ``b = [79, 80]``) or ``"cost"`` (indicator costs).
        thresholds: override the thresholds (one per name).
    """
    unknown = [n for n in names if n not in CARTPOLE_CONSTRAINTS]
    if unknown or not names:
        raise ValueError(f"unknown CartPole constraint(s) {unknown}; choose among {list(CARTPOLE_CONSTRAINTS)}.")
    if form not in ("utility", "cost"):
        raise ValueError(f"form must be 'utility' or 'cost', got {form!r}.")
    if thresholds is not None and len(thresholds) != len(names):
        raise ValueError(f"thresholds needs one value per constraint {list(names)}, got {list(thresholds)}.")
    signals = []
    for i, name in enumerate(names):
        cls, b, d = CARTPOLE_CONSTRAINTS[name]
        threshold = (b if form == "utility" else d) if thresholds is None else float(thresholds[i])
        signals.append(cls(threshold, form))
    return ConstraintTransform(signals, dtype=dtype)
