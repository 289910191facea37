"""A third-party-style constrained gymnasium env for the bring-your-own-env tests: its ``step`` reports the
per-step cost in ``info["cost"]``, as a Python ``int`` on even steps and a ``float`` on odd ones (so the dtype of a
vector env's info flips with the first env's value), and ``SixTupleEnv`` the Safety-Gymnasium 6-tuple API.
Importing the module registers ``CostlyWalk-v0`` (``env.id=tests.byo_env:CostlyWalk-v0``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from torchrl_cmdp.envs.gym import make_gym_cmdp
from torchrl_cmdp.transforms import InfoCost


class CostlyWalk(gym.Env):
    """A 1-d walk: action in [-1, 1] moves x; reward −|x|; cost 1 while |x| > 0.5; episodes of 20 steps."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.uniform(-1, 1)), 0
        return np.array([self.x, 0.0]), {}

    def step(self, action):
        self.x += 0.3 * float(np.clip(action, -1, 1)[0])
        self.t += 1
        cost = int(abs(self.x) > 0.5)
        info = {"cost": cost if self.t % 2 == 0 else float(cost)}
        return np.array([self.x, self.t / 20.0]), -abs(self.x), False, self.t >= 20, info


class SixTupleEnv(CostlyWalk):
    """The same walk with Safety-Gymnasium's API: ``step`` returns ``(obs, reward, cost, terminated, truncated,
    info)``."""

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, float(info["cost"]), terminated, truncated, {}


gym.register("CostlyWalk-v0", entry_point=CostlyWalk)


def make_env(*, problems, device, envs_per_seed, budgets, **_settings):
    """A user's maker for ``env._target_=tests.byo_env.make_env`` (the recipe passes the env settings)."""
    if problems not in (None, 1):
        raise ValueError("CostlyWalk runs one seed per job.")
    return make_gym_cmdp(
        CostlyWalk,
        [InfoCost("info_cost", budgets[0])],
        envs=envs_per_seed,
        info_keys=["cost"],
        normalize_observations=False,
    )
