"""A torch-native, batched CartPole with the reference code's start distribution, termination and horizon
(docs/reference.md §4)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, StepCounter, TransformedEnv

from torchrl_cmdp.utils import check_count

#: The classic constants, as in gymnasium's CartPole-v1.
GRAVITY, MASS_CART, MASS_POLE, HALF_LENGTH, FORCE, TAU = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
X_LIMIT, THETA_LIMIT = 2.4, 12 * 2 * math.pi / 360


class CartPoleEnv(EnvBase):
    """CartPole (explicit Euler, gymnasium ``CartPole-v1``'s equations) as a batched TorchRL environment, without a
    time limit (:class:`CartPoleCMDP` adds TorchRL's ``StepCounter``).

    * ``observation = (x, ẋ, θ, θ̇)``, float64 by default (gymnasium's internal state precision);
    * ``action`` 0 pushes left, 1 right; ``reward = 1`` every step, as gymnasium;
    * start state uniform in ``[−0.05, 0.05]⁴``; ``terminated`` when ``|x| > 2.4`` or ``|θ| > 12°``.

    Start states come from one generator (``seed``) or, with ``problem_seeds``, from one generator per leading
    batch row, so that a problem's episodes are the same in any batch (docs/conventions.md §seeds).

    The constraint signals are added by transforms (:mod:`torchrl_cmdp.transforms.constraints`), so the
    same constraints also wrap ``GymEnv("CartPole-v1")``. The reference code drops each episode's terminating
    transition; the CartPole recipe does the same.
    """

    def __init__(
        self,
        *,
        batch_size: torch.Size | tuple[int, ...] = (),
        dtype: torch.dtype = torch.float64,
        seed: int | None = None,
        device: torch.device | str | None = None,
        problem_seeds: Sequence[int] | None = None,
    ) -> None:
        super().__init__(device=device, batch_size=batch_size)
        self.dtype = dtype
        bs = self.batch_size
        high = torch.tensor([4.8, torch.finfo(dtype).max, 0.42, torch.finfo(dtype).max], dtype=dtype)
        self.observation_spec = Composite(
            observation=Bounded(-high.expand(*bs, 4), high.expand(*bs, 4), shape=(*bs, 4), dtype=dtype),
            shape=bs,
        )
        self.action_spec = Categorical(2, shape=bs)
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=dtype)
        self.done_spec = Composite(
            {k: Categorical(2, shape=(*bs, 1), dtype=torch.bool) for k in ("done", "terminated", "truncated")},
            shape=bs,
        )
        self._state = torch.zeros(*bs, 4, dtype=dtype)
        self.set_seed(seed)
        self._problem_rngs: list[torch.Generator] | None = None
        if problem_seeds is not None:
            if not bs or len(problem_seeds) != bs[0]:
                raise ValueError(
                    f"problem_seeds needs one seed per leading batch row ({tuple(bs)}), got {problem_seeds}."
                )
            self._problem_rngs = [torch.Generator().manual_seed(int(s)) for s in problem_seeds]

    def seed_problems(self, seeds: Sequence[int]) -> None:
        """(Re)seed one start-state generator per leading batch row (the on-policy trainer's per-seed streams)."""
        if not self.batch_size or len(seeds) != self.batch_size[0]:
            raise ValueError(f"seed_problems needs one seed per batch row {tuple(self.batch_size)}, got {seeds}.")
        self._problem_rngs = [torch.Generator().manual_seed(int(s)) for s in seeds]

    def rng_state(self) -> list[torch.Tensor]:
        """The start-state generators' states (one per problem row with ``problem_seeds``)."""
        return [g.get_state() for g in (self._problem_rngs or [self._rng])]

    def set_rng_state(self, states: Sequence[torch.Tensor]) -> None:
        generators = self._problem_rngs or [self._rng]
        if len(states) != len(generators):
            raise ValueError(f"expected {len(generators)} generator states, got {len(states)}.")
        for g, state in zip(generators, states, strict=True):
            g.set_state(state)

    def _set_seed(self, seed: int | None) -> None:
        self._rng = torch.Generator()
        if seed is None:
            self._rng.seed()
        else:
            self._rng.manual_seed(int(seed))

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        bs = self.batch_size
        partial = tensordict is not None and "_reset" in tensordict.keys()
        mask = tensordict.get("_reset").reshape(*bs, 1) if partial else None
        if self._problem_rngs is None:
            uniform = torch.rand(*bs, 4, generator=self._rng, dtype=self.dtype)
        else:  # each problem row from its own stream, drawn only when one of its own envs resets:
            # a row's starts do not depend on the rest of the batch
            uniform = torch.zeros(*bs, 4, dtype=self.dtype)
            for b, g in enumerate(self._problem_rngs):
                if mask is None or mask[b].any():
                    uniform[b] = torch.rand(*bs[1:], 4, generator=g, dtype=self.dtype)
        start = uniform * 0.1 - 0.05
        self._state = torch.where(mask, start, self._state) if partial else start
        done = torch.zeros(*bs, 1, dtype=torch.bool)
        return TensorDict(
            observation=self._state.clone(),
            done=done,
            terminated=done.clone(),
            truncated=done.clone(),
            batch_size=bs,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._state = cartpole_dynamics(self._state, tensordict.get("action").reshape(self.batch_size))
        x, theta = self._state[..., 0:1], self._state[..., 2:3]
        terminated = (x < -X_LIMIT) | (x > X_LIMIT) | (theta < -THETA_LIMIT) | (theta > THETA_LIMIT)
        return TensorDict(
            observation=self._state.clone(),
            reward=torch.ones(*self.batch_size, 1, dtype=self.dtype),
            done=terminated,
            terminated=terminated,
            truncated=torch.zeros_like(terminated),
            batch_size=self.batch_size,
        )


class CartPoleCMDP(TransformedEnv):
    """:class:`CartPoleEnv` with TorchRL's ``StepCounter``: ``step_count``, and ``truncated`` after
    ``max_episode_steps`` (the reference code: 200; set also when the last step terminates). The constraint signals
    are further transforms (:func:`~torchrl_cmdp.transforms.constraints.cartpole_constraints`). Other arguments as
    :class:`CartPoleEnv`; its methods (``rng_state``, ``set_rng_state``) are reachable here.
    """

    def __init__(self, *, max_episode_steps: int = 200, **kwargs) -> None:
        limit = check_count(max_episode_steps, "max_episode_steps")
        super().__init__(CartPoleEnv(**kwargs), StepCounter(max_steps=limit))

    @property
    def max_episode_steps(self) -> int:
        return self.transform.max_steps


def cartpole_dynamics(state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """One explicit-Euler step of the cart-pole: ``state[..., 4]``, ``action[...]`` in {0, 1} (docs/reference.md §4)."""
    x, x_dot, theta, theta_dot = state.unbind(-1)
    force = torch.where(action == 1, FORCE, -FORCE).to(state.dtype)
    cos, sin = torch.cos(theta), torch.sin(theta)
    total_mass, pole_mass_length = MASS_CART + MASS_POLE, MASS_POLE * HALF_LENGTH
    temp = (force + pole_mass_length * theta_dot**2 * sin) / total_mass
    theta_acc = (GRAVITY * sin - cos * temp) / (HALF_LENGTH * (4.0 / 3.0 - MASS_POLE * cos**2 / total_mass))
    x_acc = temp - pole_mass_length * theta_acc * cos / total_mass
    return torch.stack([x + TAU * x_dot, x_dot + TAU * x_acc, theta + TAU * theta_dot, theta_dot + TAU * theta_acc], -1)
