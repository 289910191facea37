"""CartPole with two constraints: tile-coded linear policies, LSTDQ and sMDPO/GDA/CBP (docs/reference.md §3–§6).

Each iteration, for every seed at once:

1. a TorchRL ``Collector`` runs ``π_t`` on a ``[B, N]``-batched :class:`~torchrl_cmdp.envs.CartPoleCMDP` with the
   constraint transform: ``N`` whole trajectories per seed, post-processed by
   :class:`~torchrl_cmdp.estimators.FirstEpisodeReturns` (each row's first episode without its terminating
   transition, the reference code's handling, docs/reference.md §4; truncation at 200 steps is kept);
2. ``Q̂_r, Q̂_c`` by :class:`~torchrl_cmdp.estimators.LSTDQEstimator`; ``V̂_r, V̂_c`` are the Monte-Carlo discounted
   returns of the same trajectories (``FirstEpisodeReturns``' ``returns``: the reported Return, ``CV = b − V̂_c``);
3. the dual step with ``V̂_c``, then the primal step with ``λ_t`` (docs/reference.md §5).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from tqdm.auto import tqdm

from torchrl_cmdp.algorithms import check_hyperparameters, get_algorithm
from torchrl_cmdp.envs.cartpole import CartPoleCMDP
from torchrl_cmdp.estimators.episodes import FirstEpisodeReturns
from torchrl_cmdp.estimators.lstdq import LSTDQEstimator
from torchrl_cmdp.io.tables import Table
from torchrl_cmdp.modules.linear import make_linear_actor
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier
from torchrl_cmdp.modules.sampling import PerProblemCategorical
from torchrl_cmdp.transforms.constraints import cartpole_constraints
from torchrl_cmdp.transforms.tile_coding import TileCoder
from torchrl_cmdp.utils import as_hyperparameter, check_count, check_seeds

#: The reference code hard-codes the dual bound U = 70 for CartPole, so λ ∈ [0, 140] per constraint (docs/reference.md
#: §4).
CARTPOLE_DUAL_BOUND = 70.0


class CartPolePrimalDualTrainer:
    """sMDPO, GDA or CBP with tile-coded linear policies on CartPole, ``B`` seeds batched.

    Args:
        algorithm: ``"smdpo"``, ``"gda"`` or ``"cbp"``.
        seeds: run numbers (they seed the environment, the actions and sMDPO's ``θ₀ ~ N(0, 1)``).
        trajectories: whole trajectories per seed and iteration, ``N`` (the reference code: 50).
        hyperparameters: overrides of the Table-3 defaults (``torchrl_cmdp/conf/hyperparameters``).
        gamma: discount (0.99).
        constraint_form: ``"utility"`` (the reference code's, ``b = [79, 80]``) or ``"cost"`` (indicator costs).
        ridge: LSTDQ's ridge (0: minimum-norm least squares, the reference code).
        max_multiplier: ``λ_max`` (the reference code: 2U = 140).
        max_episode_steps: the horizon (200).
        coder: the tile coder (default: the reference code's 8 tilings × 4 tiles, 4096 features; docs/reference.md §4).
        initial_multiplier: ``λ₀`` (1).

    Every seed has its own random streams (start states, actions, ``θ₀``), so its rows are the same in any
    batch; a seed whose policy or estimates stop being finite is isolated (its rows end, the others go on;
    docs/conventions.md §divergence). :meth:`state_dict` holds the whole state, so a run resumed from it gives
    the numbers of an uninterrupted one.
    """

    def __init__(
        self,
        algorithm: str,
        seeds: Sequence[int],
        trajectories: int = 50,
        hyperparameters: Mapping[str, Any] | None = None,
        *,
        gamma: float = 0.99,
        constraint_form: str = "utility",
        ridge: float = 0.0,
        max_multiplier: float = 2 * CARTPOLE_DUAL_BOUND,
        max_episode_steps: int = 200,
        coder: TileCoder | None = None,
        progress: bool = True,
        initial_multiplier: float = 1.0,
    ) -> None:
        hp = check_hyperparameters(algorithm, hyperparameters, setting="cartpole")
        seeds = check_seeds(seeds)
        trajectories = check_count(trajectories, "trajectories")
        self.algorithm, self.seeds, self.hp = algorithm, seeds, hp
        self.trajectories, self.horizon, self.progress = int(trajectories), int(max_episode_steps), progress
        self.gamma = float(as_hyperparameter(gamma, "gamma", high=1.0))
        B, N = len(seeds), self.trajectories
        self.transform = cartpole_constraints(form=constraint_form, dtype=torch.float64)
        self.constraints = self.transform.constraints
        self.env = TransformedEnv(
            CartPoleCMDP(batch_size=(B, N), max_episode_steps=max_episode_steps, problem_seeds=seeds), self.transform
        )
        self.coder = coder if coder is not None else TileCoder()
        parts = get_algorithm(algorithm).linear(seeds, self.coder, self.constraints, self.gamma, max_multiplier, **hp)
        self.policy, self.primal_step = parts.policy, parts.primal_step
        self.multiplier = LagrangeMultiplier(
            self.constraints, parts.rule, max_multiplier, batch_shape=(B,), init=initial_multiplier
        )
        # per-seed random streams for the actions (and the env's starts): a seed's run is the same in any batch
        self.actor = make_linear_actor(self.policy, self.coder, seeds=seeds)
        self.sampler: PerProblemCategorical = self.actor[-1].module
        self.diverged_at = torch.full((B,), -1, dtype=torch.long)
        self.iteration = 0
        self._logs: dict[str, list[torch.Tensor]] = {k: [] for k in _LOG_KEYS}
        self.lstdq = LSTDQEstimator(self.coder.n_features, self.gamma, ridge)
        self.first_episodes = FirstEpisodeReturns(self.gamma)
        self.collector = Collector(
            self.env,
            self.actor,
            frames_per_batch=B * N * self.horizon,
            total_frames=-1,
            auto_register_policy_transforms=False,
        )
        self._iterator = iter(self.collector)

    # ------------------------------------------------------------------------------------------------ data
    @torch.no_grad()
    def collect(self) -> tuple[TensorDict, torch.Tensor, torch.Tensor]:
        """``N`` fresh trajectories per seed: the padded samples ``[B, N·H]`` (with a ``mask``), the Monte-Carlo
        discounted returns ``[B, 1 + K]`` of reward and constraints, and the mean kept episode length ``[B]``."""
        self.collector.reset()
        data = next(self._iterator)  # [B, N, H]
        episodes = self.first_episodes(data)
        valid = episodes.get("mask")
        next_action = data["action"].roll(-1, -1)
        # the horizon: a' ~ π_t(·|s') as the reference code does
        needs_fresh = valid & data["next", "truncated"][..., 0]
        if needs_fresh.any():
            # per seed, the (at most N) truncated steps, padded to a common count
            order = needs_fresh.reshape(data.shape[0], -1).to(torch.int8).argsort(dim=-1, descending=True, stable=True)
            width = int(needs_fresh.reshape(data.shape[0], -1).sum(-1).max())
            pick = order[:, :width]
            next_obs = (
                data["next", "observation"]
                .reshape(data.shape[0], -1, 4)
                .gather(1, pick.unsqueeze(-1).expand(-1, -1, 4))
            )
            logits = self.actor[0](TensorDict(observation=next_obs, batch_size=pick.shape))["logits"]
            fresh = self.sampler.sample_counts(logits, needs_fresh.reshape(data.shape[0], -1).sum(-1))
            flat_next = next_action.reshape(data.shape[0], -1)
            chosen = torch.where(
                needs_fresh.reshape(data.shape[0], -1).gather(1, pick), fresh, flat_next.gather(1, pick)
            )
            next_action = flat_next.scatter(1, pick, chosen).reshape(data.shape)
        B = data.shape[0]
        flat = data.reshape(B, -1)
        obs, action = flat["observation"], flat["action"]
        next_obs = flat["next", "observation"]
        tile_indices = flat["tile_indices"]  # [B, M, A, T]: written by the collector's actor
        return (
            TensorDict(
                observation=obs,
                action=action,
                tile_indices=tile_indices,
                logits=flat["logits"],  # π_t's, as the actor computed them while collecting
                features=tile_indices.gather(
                    -2, action.view(B, -1, 1, 1).expand(-1, -1, 1, tile_indices.shape[-1])
                ).squeeze(-2),
                next_features=self.coder(next_obs, next_action.reshape(B, -1)),
                next=TensorDict(
                    reward=flat["next", "reward"].to(torch.float64),
                    cost=flat["next", "cost"].to(torch.float64),
                    batch_size=flat.shape,
                ),
                mask=valid.reshape(B, -1),
                batch_size=flat.shape,
            ),
            episodes.get("returns"),  # [B, 1+K]
            episodes.get("episode_length"),
        )

    # ------------------------------------------------------------------------------------------------ loop
    def train(
        self,
        iterations: int = 150,
        *,
        checkpoint: Callable[[dict[str, Any]], None] | None = None,
        checkpoint_every: int = 0,
    ) -> Table:
        """Run up to iteration ``iterations`` (continuing from :attr:`iteration` after :meth:`load_state_dict`);
        one row per (seed, iteration) with the sampled performance of ``π_t``. ``checkpoint`` is called with
        :meth:`state_dict` every ``checkpoint_every`` iterations."""
        iterations = check_count(iterations, "iterations")
        bar = tqdm(range(self.iteration, iterations), desc=f"cartpole {self.algorithm}", disable=not self.progress)
        for t in bar:
            samples, returns, lengths = self.collect()
            weights = self.lstdq(samples).get(self.lstdq.tensor_keys.weights)  # [B, d, 1+K]
            finite = ~self.sampler.nonfinite & torch.isfinite(weights).flatten(1).all(-1)
            finite &= torch.isfinite(returns).all(-1)
            self.sampler.nonfinite.zero_()
            self.diverged_at = torch.where(~finite & (self.diverged_at < 0), t, self.diverged_at)
            dead = self.diverged_at >= 0
            weights = torch.where(dead.view(-1, 1, 1), 0.0, weights)  # an isolated seed cannot disturb the rest
            returns = torch.where(dead.view(-1, 1), 0.0, returns)
            j_cost = returns[:, 1:]
            lam_t = self.multiplier.value.clone()
            for key, value in zip(
                _LOG_KEYS, (returns[:, 0], self.constraints.violation(j_cost), lam_t, lengths), strict=True
            ):
                self._logs[key].append(value)
            self.multiplier.step(j_cost)
            self.primal_step(samples, weights, lam_t, dead)
            self.iteration = t + 1
            if checkpoint is not None and checkpoint_every and self.iteration % checkpoint_every == 0:
                checkpoint(self.state_dict())
        self.collector.shutdown()
        return self._table(self._logs)

    def state_dict(self) -> dict[str, Any]:
        """The whole state: policy, multiplier (and its rule's state), the random streams of the actions and the
        env's starts, the diverged seeds, the iteration and the log so far."""
        return {
            "iteration": self.iteration,
            "policy": self.policy.state_dict(),
            "multiplier": self.multiplier.state_dict(),
            "sampler": self.sampler.state_dict(),
            "env_rng": self.env.base_env.rng_state(),
            "diverged_at": self.diverged_at.clone(),
            "logs": {k: list(v) for k, v in self._logs.items()},
            "seeds": list(self.seeds),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if list(state["seeds"]) != self.seeds:
            raise ValueError(f"the state is of seeds {state['seeds']}, this trainer's are {self.seeds}.")
        self.policy.load_state_dict(state["policy"])
        self.multiplier.load_state_dict(state["multiplier"])
        self.sampler.load_state_dict(state["sampler"])
        self.env.base_env.set_rng_state(state["env_rng"])
        self.diverged_at = state["diverged_at"].clone()
        self._logs = {k: list(v) for k, v in state["logs"].items()}
        self.iteration = int(state["iteration"])

    def table_so_far(self) -> Table:
        """The rows of the iterations run so far (partial metrics after a failure)."""
        return self._table(self._logs)

    def _table(self, logs: dict[str, list[torch.Tensor]]) -> Table:
        if not logs["return"]:
            return Table({})
        stacked = {k: torch.stack(v, 0) for k, v in logs.items()}  # [T, B, ...]
        T, B = stacked["return"].shape
        end = torch.where(self.diverged_at >= 0, self.diverged_at, T)  # a diverged seed's rows end before it
        keep = (torch.arange(T).unsqueeze(0) < end.unsqueeze(1)).reshape(-1).numpy()  # [B·T], seed-major
        columns: dict[str, np.ndarray] = {
            "algorithm": np.full(T * B, self.algorithm, dtype=object),
            "seed": np.repeat(np.asarray(self.seeds), T),
            "iteration": np.tile(np.arange(T), B),
        }
        for key, value in self.hp.items():
            columns[key] = np.full(T * B, value, dtype=object)
        columns["trajectories"] = np.full(T * B, self.trajectories)
        columns["return"] = stacked["return"].T.reshape(-1).numpy()
        for k in range(len(self.constraints)):
            columns[f"cv_{k}"] = stacked["cv"][..., k].T.reshape(-1).numpy()
        for k in range(len(self.constraints)):
            columns[f"lam_{k}"] = stacked["lam"][..., k].T.reshape(-1).numpy()
        columns["episode_length"] = stacked["episode_length"].T.reshape(-1).numpy()
        return Table({name: values[keep] for name, values in columns.items()})

    @property
    def diverged(self) -> list[dict[str, Any]]:
        """The seeds that diverged: ``{"config", "seed", "iteration"}`` each."""
        return [
            {"config": dict(self.hp), "seed": self.seeds[b], "iteration": int(self.diverged_at[b])}
            for b in torch.nonzero(self.diverged_at >= 0).flatten().tolist()
        ]


_LOG_KEYS = ("return", "cv", "lam", "episode_length")
