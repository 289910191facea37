"""Tabular CMDPs: the model container, a batched TorchRL environment that samples its MDP, and the constrained
environment: that env with the constraint transform adding ``cost`` (the design of every constrained env here)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, StepCounter, TransformedEnv

from torchrl_cmdp.constraints import ConstraintSet
from torchrl_cmdp.transforms.constraints import tabular_constraints
from torchrl_cmdp.utils import check_count


def check_discount(gamma: float, name: str = "gamma") -> float:
    """Validate a discount factor: it must lie in the open interval (0, 1)."""
    gamma = float(gamma)
    if not 0.0 < gamma < 1.0:
        raise ValueError(f"{name} must be in (0, 1), got {gamma}.")
    return gamma


class _TabularSizes:
    """``n_states``, ``n_actions``, ``n_constraints`` of anything holding ``P [S, A, S]`` and ``constraints``."""

    P: torch.Tensor
    constraints: ConstraintSet

    @property
    def n_states(self) -> int:
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        return self.P.shape[1]

    @property
    def n_constraints(self) -> int:
        return len(self.constraints)


@dataclass(frozen=True)
class TabularCMDP(_TabularSizes):
    """A finite discounted CMDP ``⟨S, A, P, r, c, ρ, γ⟩`` with declared constraints (docs/reference.md §1).

    Attributes:
        P: transition kernel ``P[s, a, s']``, float64.
        reward: ``r[s, a]``.
        cost: constraint signals ``c[s, a, k]`` (utilities or costs as ``constraints`` declares).
        rho: initial distribution ``ρ[s]``.
        gamma: discount factor in (0, 1).
        constraints: one :class:`~torchrl_cmdp.constraints.Constraint` per ``k``.
    """

    P: torch.Tensor
    reward: torch.Tensor
    cost: torch.Tensor
    rho: torch.Tensor
    gamma: float
    constraints: ConstraintSet

    def __post_init__(self) -> None:
        check_discount(self.gamma)
        S, A, S2 = self.P.shape
        if S != S2:
            raise ValueError(f"P must have shape [S, A, S], got {tuple(self.P.shape)}.")
        if self.reward.shape != (S, A):
            raise ValueError(f"reward must have shape {(S, A)}, got {tuple(self.reward.shape)}.")
        if self.cost.shape != (S, A, len(self.constraints)):
            raise ValueError(
                f"cost must have shape {(S, A, len(self.constraints))} (one slice per constraint), "
                f"got {tuple(self.cost.shape)}."
            )
        if self.rho.shape != (S,):
            raise ValueError(f"rho must have shape {(S,)}, got {tuple(self.rho.shape)}.")
        if not torch.allclose(self.P.sum(-1), torch.ones_like(self.P[..., 0]), atol=1e-8):
            raise ValueError("every row P[s, a, :] must sum to 1.")
        if not torch.isclose(self.rho.sum(), torch.ones_like(self.rho.sum()), atol=1e-8):
            raise ValueError("rho must sum to 1.")

    def replace(self, **changes) -> TabularCMDP:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


class TabularMDPEnv(_TabularSizes, EnvBase):
    """A batched TorchRL environment that samples the MDP of a :class:`TabularCMDP` (no constraint signal: the
    :class:`TabularCMDPEnv` adds it by a transform).

    Each step reads the state ``s`` and the action ``a``, writes ``reward = r(s, a)`` (shape ``[*B, 1]``) and
    draws ``s' ~ P(·|s, a)``; resets draw ``s ~ ρ``. The CMDP is infinite-horizon: ``done`` never fires here
    (:class:`TabularCMDPEnv` adds a step counter and an optional time limit). The model tensors are buffers
    (``env.P``, ``env.r``, ``env.c``, ``env.rho``) and :attr:`model` returns them as a :class:`TabularCMDP`.
    """

    def __init__(
        self,
        model: TabularCMDP,
        *,
        batch_size: torch.Size | tuple[int, ...] = (),
        dtype: torch.dtype = torch.float32,
        seed: int | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__(device=device, batch_size=batch_size)
        self.output_dtype = dtype
        self._set_model(model)
        self._state = torch.zeros(self.batch_size, dtype=torch.long, device=self.device)
        self.set_seed(seed)

    # ----------------------------------------------------------------------------------------- model
    def _set_model(self, model: TabularCMDP) -> None:
        self._gamma = model.gamma
        self.constraints = model.constraints
        for name, value in (("P", model.P), ("r", model.reward), ("c", model.cost), ("rho", model.rho)):
            value = value.to(device=self.device, dtype=torch.float64)
            if name in self._buffers:
                self._buffers[name] = value
            else:
                self.register_buffer(name, value)
        self._make_specs()

    @property
    def model(self) -> TabularCMDP:
        """The CMDP as tensors ``(P, r, c, ρ, γ, constraints)`` for model-based use."""
        return TabularCMDP(self.P, self.r, self.c, self.rho, self._gamma, self.constraints)

    @property
    def gamma(self) -> float:
        return self._gamma

    def _make_specs(self) -> None:
        bs = self.batch_size
        was_locked = self.is_spec_locked
        if was_locked:
            self.set_spec_lock_(False)
        self.observation_spec = Composite(
            observation=Categorical(self.n_states, shape=bs, device=self.device),
            shape=bs,
            device=self.device,
        )
        self.action_spec = Categorical(self.n_actions, shape=bs, device=self.device)
        self.reward_spec = Composite(
            reward=Unbounded(shape=(*bs, 1), dtype=self.output_dtype, device=self.device),
            shape=bs,
            device=self.device,
        )
        self.done_spec = Composite(
            {
                key: Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=self.device)
                for key in ("done", "terminated", "truncated")
            },
            shape=bs,
            device=self.device,
        )
        if was_locked:
            self.set_spec_lock_(True)

    # ----------------------------------------------------------------------------------------- dynamics
    def _set_seed(self, seed: int | None) -> None:
        self._rng = torch.Generator(device=self.device)
        if seed is None:
            self._rng.seed()
        else:
            self._rng.manual_seed(int(seed))

    def _sample(self, probs: torch.Tensor) -> torch.Tensor:
        flat = probs.reshape(-1, probs.shape[-1])
        return torch.multinomial(flat, 1, generator=self._rng).reshape(probs.shape[:-1])

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        bs = self.batch_size
        start = self._sample(self.rho.expand(*bs, self.n_states))
        if tensordict is not None and "_reset" in tensordict.keys():
            self._state = torch.where(tensordict.get("_reset").reshape(bs), start, self._state)
        else:
            self._state = start
        done = torch.zeros((*bs, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            observation=self._state.clone(),
            done=done,
            terminated=done.clone(),
            truncated=done.clone(),
            batch_size=bs,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        state, action = self._state, tensordict.get("action").reshape(self.batch_size).long()
        next_state = self._sample(self.P[state, action])
        self._state = next_state
        never = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            observation=next_state.clone(),
            reward=self.r[state, action].unsqueeze(-1).to(self.output_dtype),
            done=never,
            terminated=never.clone(),
            truncated=never.clone(),
            batch_size=self.batch_size,
            device=self.device,
        )


class TabularCMDPEnv(TransformedEnv):
    """A batched constrained environment of a :class:`TabularCMDP`: :class:`TabularMDPEnv` with TorchRL's
    ``StepCounter`` (``step_count``; ``truncated`` after ``max_episode_steps`` when set) and the constraint
    transform (:func:`~torchrl_cmdp.transforms.constraints.tabular_constraints`) writing ``cost = c(s, a, ·)``
    (shape ``[*B, K]``, in the sense the constraints declare, in the reward spec).

    The base env's model is reachable as on it (``env.P``, ``env.r``, ``env.c``, ``env.rho``, :attr:`model`,
    ``env.n_states``, …); :attr:`constraints` is the cost transform's declaration. Other arguments as
    :class:`TabularMDPEnv`.
    """

    def __init__(
        self,
        model: TabularCMDP,
        *,
        batch_size: torch.Size | tuple[int, ...] = (),
        max_episode_steps: int | None = None,
        dtype: torch.dtype = torch.float32,
        seed: int | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        if max_episode_steps is not None:
            max_episode_steps = check_count(max_episode_steps, "max_episode_steps")
        base = TabularMDPEnv(model, batch_size=batch_size, dtype=dtype, seed=seed, device=device)
        cost = tabular_constraints(model.cost, model.constraints, dtype=dtype)
        super().__init__(base, Compose(StepCounter(max_steps=max_episode_steps), cost))

    @property
    def constraints(self) -> ConstraintSet:
        return self.transform[-1].constraints

    def _set_model(self, model: TabularCMDP) -> None:
        """Replace the CMDP (same numbers of states, actions and constraints), the cost transform's tables and
        declarations with it."""
        if model.cost.shape != self.base_env.c.shape:
            raise ValueError(
                f"the new model's cost has shape {tuple(model.cost.shape)}, the env's {tuple(self.c.shape)}."
            )
        self.base_env._set_model(model)
        cost = self.transform[-1]
        for signal, table, constraint in zip(cost.signals, model.cost.unbind(-1), model.constraints, strict=True):
            signal.table = table.to(torch.float64)
            signal.constraint = constraint
        cost.constraints = model.constraints
