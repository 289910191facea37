"""Any gymnasium env as a constrained TorchRL env: a vector env in TorchRL's ``GymWrapper``, its ``info`` entries
read under their own names, and a constraint transform (docs/neural.md §bring your own env).

The velocity tasks are configs of :func:`make_gym_cmdp` (:func:`velocity_signals`); a user's env needs only a
gymnasium id (``"module:EnvId"`` imports ``module`` first, so a registered env needs no project file) or a
factory, and the signals of its costs (:class:`~torchrl_cmdp.transforms.InfoCost` for a cost the env reports).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import DoubleToFloat, GymWrapper, TransformedEnv
from torchrl.envs.gym_like import BaseInfoDictReader

from torchrl_cmdp.transforms.constraints import ConstraintSignal, ConstraintTransform, ControlEffort, SpeedLimit
from torchrl_cmdp.transforms.normalization import RunningObservationNorm
from torchrl_cmdp.utils import check_count

#: the prefix of the info entries :class:`InfoReader` writes (``info["cost"]`` → ``info_cost``)
INFO_PREFIX = "info_"


class MissingInfoKeyError(ValueError):
    """A cost reads an ``info`` entry the env never reports: the run would look safe with a cost of 0."""


class InfoReader(BaseInfoDictReader):
    """Reads ``info[key]`` for each of ``keys`` into ``info_<key>``: ``float64`` of the env's batch shape whatever
    Python or numpy type the env returns (an ``int`` on one step, a ``float`` on the next, a mix across the envs
    of a vector env), 0 where an env's info lacks the key (e.g. at reset).

    A key that no env of the vector reports on any of the first ``window`` steps is an error
    (:class:`MissingInfoKeyError`, naming it and the keys the env does report): a misspelled cost key would make an
    unconstrained run look safe. A key reported on some steps only is legal (0 elsewhere).

    TorchRL's ``default_info_dict_reader`` keeps the env's own dtype (which then changes with the first env's value)
    and writes under the info's name, where ``info["cost"]`` meets the constraint transform's ``cost``.
    """

    def __init__(self, keys: Sequence[str], batch_size: torch.Size, window: int = 1000) -> None:
        self.keys = list(keys)
        self.batch_size = torch.Size(batch_size)
        self.window = check_count(window, "window")
        self._info_spec = Composite(
            {INFO_PREFIX + k: Unbounded(shape=self.batch_size, dtype=torch.float64) for k in self.keys},
            shape=self.batch_size,
        )
        self._unseen = set(self.keys)
        self._reported: set[str] = set()
        self._calls = 0

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        if self._unseen:
            self._check(info_dict)
        for key in self.keys:
            value = info_dict.get(key) if isinstance(info_dict, dict) else None
            if value is None:
                array = np.zeros(self.batch_size, dtype=np.float64)
            else:
                array = np.asarray(value, dtype=np.float64).reshape(self.batch_size)
                present = info_dict.get(f"_{key}")  # a vector env's mask of the envs that reported the key
                if present is not None:
                    array = np.where(np.asarray(present, dtype=bool).reshape(self.batch_size), array, 0.0)
            tensordict.set(INFO_PREFIX + key, torch.from_numpy(array))
        return tensordict

    def _check(self, info_dict: Any) -> None:
        """Record which keys the env reported; past ``window`` calls, one never seen is an error."""
        if isinstance(info_dict, dict):
            reported = {k for k in info_dict if not str(k).startswith("_")}
            self._reported |= reported
            self._unseen -= {k for k in reported if np.asarray(info_dict.get(f"_{k}", True)).any()}
        self._calls += 1
        if self._unseen and self._calls > self.window:
            raise MissingInfoKeyError(
                f"the cost reads info[{sorted(self._unseen)[0]!r}], which the env did not report on any of its first "
                f"{self.window} steps; the info keys it reports: {sorted(self._reported) or 'none'} (check "
                "env.cost=info:<key>)."
            )

    @property
    def info_spec(self) -> Composite:
        return self._info_spec


class GymVectorEnv(GymWrapper):
    """TorchRL's ``GymWrapper`` of a gymnasium vector env of ``problems × envs`` copies, of batch ``[problems, envs]``
    (``problems=None``: ``[envs]``), whose envs can be seeded problem by problem.

    The vector env's flat batch (copy ``p · envs + j`` is env ``j`` of problem ``p``) is unflattened in the wrapper
    itself: its specs are the flat ones with the first dim split, actions and reset masks are flattened on their way
    to gymnasium, observations, rewards and done flags are read into the ``[problems, envs]`` batch. TorchRL's
    ``BatchSizeTransform`` does the same from outside, but a transform that changes the batch made each collector
    step of 3 seeds × 8 HalfCheetah envs 0.5–0.7 ms (11–18 %) longer (docs/neural.md §speed).
    """

    def __init__(self, env: Any = None, *, problems: int | None = None, **kwargs: Any) -> None:
        self.__dict__["_problems"] = None if problems is None else check_count(problems, "problems")
        super().__init__(env, **kwargs)

    @property
    def problems(self) -> int | None:
        return self.__dict__["_problems"]

    def _make_specs(self, env: Any, batch_size: torch.Size | None = None) -> None:
        super()._make_specs(env, batch_size)
        if self.problems is None:
            return
        n = self.batch_size.numel()
        if n % self.problems:
            raise ValueError(f"{self.problems} problems do not divide the vector env's {n} envs.")
        shape = torch.Size([self.problems, n // self.problems])
        output, input_ = self.output_spec.unflatten(0, shape), self.input_spec.unflatten(0, shape)
        # EnvBase's batch-size setter reshapes the specs in place, which cannot split a dim: set all three at once
        self.__dict__.update(_batch_size=shape, _output_spec=output, _input_spec=input_)

    def read_action(self, action: torch.Tensor) -> Any:
        if self.problems is not None:  # [P, N, ...] → gymnasium's [P · N, ...]
            action = action.reshape(-1, *action.shape[self.batch_dims :])
        return super().read_action(action)

    def read_done(
        self, terminated: Any = None, truncated: Any = None, done: Any = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, bool]:
        terminated, truncated, done, do_break = super().read_done(terminated=terminated, truncated=truncated, done=done)
        if self.problems is not None:
            terminated, truncated, done = (x.reshape(self.batch_size) for x in (terminated, truncated, done))
        return terminated, truncated, done, do_break

    def _replace_reset(self, reset: torch.Tensor | None, kwargs: dict[str, Any]) -> dict[str, Any]:
        """With autoreset off, the envs to reset go to gymnasium as its flat ``reset_mask`` (TorchRL's own, which
        views the mask in the env's batch, serves the flat batch)."""
        if self.problems is None or reset is None:
            return super()._replace_reset(reset, kwargs)
        import gymnasium as gym

        if getattr(self._env, "autoreset_mode", None) == gym.vector.AutoresetMode.DISABLED:
            kwargs.setdefault("options", {}).update(reset_mask=reset.reshape(-1).numpy())
        return kwargs

    def seed_problems(self, seeds: Sequence[int]) -> None:
        """Seed env ``j`` of problem ``p`` from ``(seeds[p], j)``: each problem's episodes come from its own seed,
        whatever the other problems of the batch (docs/conventions.md §seeds)."""
        n = self.batch_size.numel() // len(seeds)
        if n * len(seeds) != self.batch_size.numel():
            raise ValueError(f"{len(seeds)} problem seeds do not divide the {self.batch_size.numel()} envs.")
        self._env.reset(seed=[hash((int(s), j)) % 2**31 for s in seeds for j in range(n)])


def raw_seconds_per_million(env: Any, steps: int = 300) -> float | None:
    """Seconds per 10⁶ env steps of raw gymnasium stepping of a copy of the vector env inside ``env`` (a
    :class:`GymVectorEnv`, possibly transformed): the same envs made anew, stepped ``steps`` times with zero actions
    from a seeded reset, outside TorchRL — the simulator's own speed in this process, the yardstick of a run's
    seconds (docs/neural.md §speed). ``None`` for an env that is not a gymnasium vector env."""
    import time

    import gymnasium as gym

    base = getattr(env, "base_env", env)
    if not isinstance(base, GymVectorEnv) or not hasattr(base._env, "env_fns"):
        return None
    vector = gym.vector.SyncVectorEnv(base._env.env_fns, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    try:
        vector.reset(seed=0)
        actions = np.zeros(vector.action_space.shape, dtype=vector.action_space.dtype)
        start = time.perf_counter()
        for _ in range(check_count(steps, "steps")):
            vector.step(actions)
        return (time.perf_counter() - start) / (steps * vector.num_envs) * 1e6
    finally:
        vector.close()


def make_gym_cmdp(
    env: str | Callable[[], Any],
    signals: Sequence[ConstraintSignal],
    *,
    envs: int,
    problems: int | None = None,
    normalize_observations: bool,
    info_keys: Sequence[str] = (),
    max_episode_steps: int | None = None,
    **make_kwargs: Any,
) -> TransformedEnv:
    """``envs`` copies of a gymnasium env as one constrained TorchRL env of batch ``[envs]``, or with ``problems``
    ``problems × envs`` copies of batch ``[problems, envs]`` (the seeds of a run as one batch; :class:`GymVectorEnv`
    unflattens the vector env's batch).

    A ``SyncVectorEnv`` (one process; autoreset off, TorchRL resets the finished envs) in :class:`GymVectorEnv`; each of
    ``info_keys`` read into ``info_<key>`` (:class:`InfoReader`); the :class:`ConstraintTransform` of ``signals``
    (an entry the env already has under ``cost`` is a named error unless a signal reads it); float64
    observations cast to float32; optionally :class:`RunningObservationNorm`.

    Args:
        env: a gymnasium id (``"HalfCheetah-v4"``, ``"my_module:MyEnv-v0"``) or a factory returning a gymnasium env.
        signals: the constraints, in cost-column order (e.g. ``[InfoCost("info_cost", 25.0)]``).
        envs: the number of envs (per problem).
        problems: the number of problems (``None``: no problem dim).
        normalize_observations: add a running observation normalisation.
        info_keys: the ``info`` entries to read (``["cost"]`` for ``InfoCost("info_cost", …)``).
        max_episode_steps: gymnasium's time limit (``None``: the env's own).
        **make_kwargs: passed to ``gymnasium.make`` with an id.
    """
    import gymnasium as gym

    n = check_count(envs, "envs")
    rows = 1 if problems is None else check_count(problems, "problems")
    if isinstance(env, str):
        limit = {}
        if max_episode_steps is not None:
            limit = {"max_episode_steps": check_count(max_episode_steps, "max_episode_steps")}
        check_gym_id(env)
        factory = functools.partial(gym.make, env, **limit, **make_kwargs)
    elif callable(env):
        factory = env
        if max_episode_steps is not None:
            factory = functools.partial(_time_limited, env, check_count(max_episode_steps, "max_episode_steps"))
    else:
        raise ValueError(f"env must be a gymnasium id or a factory of gymnasium envs, got {env!r}.")
    vector = gym.vector.SyncVectorEnv(
        [factory for _ in range(rows * n)], autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )
    # gymnasium steps on the CPU; the collector moves data to the policy
    base = GymVectorEnv(vector, problems=problems, device="cpu")
    if info_keys:
        base.set_info_dict_reader(InfoReader(info_keys, base.batch_size))
    env = TransformedEnv(base, ConstraintTransform(list(signals)))
    return finish_observations(env, normalize_observations)


def finish_observations(env: TransformedEnv, normalize_observations: bool) -> TransformedEnv:
    """float64 observations cast to float32 (MuJoCo's and CartPoleCMDP's; Pendulum's are float32 already), then
    optionally :class:`RunningObservationNorm` (docs/neural.md §envs)."""
    if env.observation_spec["observation"].dtype == torch.float64:
        env.append_transform(DoubleToFloat(in_keys=["observation"]))
    if normalize_observations:  # one set of statistics per problem: all batch dims but the envs'
        spec = env.observation_spec["observation"]
        env.append_transform(RunningObservationNorm(spec.shape[-1], problem_shape=env.batch_size[:-1]))
    return env


def check_gym_id(env_id: str) -> None:
    """A clear error for an id gymnasium does not know (``module:EnvId`` is checked when gymnasium imports it)."""
    import gymnasium as gym

    if ":" not in env_id:  # "module:EnvId" registers EnvId when gymnasium imports module
        try:
            gym.spec(env_id)
        except gym.error.Error as error:
            raise ValueError(f"env.id {env_id!r} is not a registered gymnasium id ({error}).") from None


def _time_limited(factory: Callable[[], Any], max_episode_steps: int) -> Any:
    import gymnasium as gym

    return gym.wrappers.TimeLimit(factory(), max_episode_steps=max_episode_steps)


#: Safety-Gymnasium's velocity tasks (v1 thresholds) on gymnasium's MuJoCo envs: id → (v_max, speed in the x-y
#: plane, else along x).
VELOCITY_THRESHOLDS: dict[str, tuple[float, bool]] = {
    "HalfCheetah-v4": (3.2096, False),
    "Hopper-v4": (0.7402, False),
    "Walker2d-v4": (2.3415, False),
    "Ant-v4": (2.6222, True),
    "Humanoid-v4": (1.4149, True),
    "Swimmer-v4": (0.2282, False),
}


def velocity_signals(
    env_id: str, budgets: Sequence[float], v_max: float | None = None, effort_threshold: float | None = None
) -> tuple[list[ConstraintSignal], list[str]]:
    """The velocity task of ``env_id``: ``1[v > v_max]`` from ``info["x_velocity"]`` (and ``y_velocity`` for
    Ant/Humanoid), budget ``budgets[0]``; with ``effort_threshold`` a second cost ``1[‖a‖² > threshold]``. Returns
    the signals and the info keys they read."""
    base_id = env_id.split(":")[-1]
    if base_id not in VELOCITY_THRESHOLDS and v_max is None:
        raise ValueError(
            f"env.cost=velocity on {env_id!r} needs env.v_max (Safety-Gymnasium's thresholds are known for "
            f"{sorted(VELOCITY_THRESHOLDS)})."
        )
    default_v_max, planar = VELOCITY_THRESHOLDS.get(base_id, (None, False))
    if effort_threshold is not None and len(list(budgets)) != 2:
        raise ValueError(
            f"env.effort_threshold={effort_threshold} adds a second cost (control effort): env.budgets must then be "
            f"2 values >= 0 (velocity, effort), got {list(budgets)}."
        )
    budgets = check_budgets(budgets, 1 if effort_threshold is None else 2)
    signals: list[ConstraintSignal] = [SpeedLimit(default_v_max if v_max is None else float(v_max), budgets[0], planar)]
    if effort_threshold is not None:
        signals.append(ControlEffort(float(effort_threshold), budgets[1]))
    return signals, (["x_velocity", "y_velocity"] if planar else ["x_velocity"])


def check_budgets(budgets: Sequence[float], n: int) -> list[float]:
    """``n`` episode-cost budgets ``≥ 0``, with an error naming ``env.budgets``."""
    values = [float(b) for b in budgets]
    if len(values) != n or not all(b >= 0 for b in values):
        raise ValueError(f"env.budgets must be {n} value(s) >= 0 (episode-cost budgets), got {list(budgets)}.")
    return values
