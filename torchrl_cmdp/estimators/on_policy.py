"""The estimators of the on-policy trainer: one collected batch in, per-problem estimates out
(docs/algorithms.md §protocol).

Each is called on the collector's batch ``[*P, N, T]`` and returns a TensorDict of batch ``[*P]`` holding the
dual step's ``cost_estimate`` ``[*P, K]``, the per-problem statistics named in ``metric_keys`` (logged by the
trainer) and whatever its primal update reads. Optionally ``finite`` ``[*P]``: ``False`` marks a problem whose
estimates stopped being finite (the trainer isolates it; docs/conventions.md §divergence). Both keys are
``_AcceptedKeys`` of the estimator (``set_keys``), which the trainer reads them under.

* :class:`EpisodeEstimator` (off-policy methods): Monte-Carlo statistics of the episodes that ended and the windowed
  episode cost; :class:`GAEEpisodeEstimator` (on-policy neural policies): the same, and GAE advantages written into
  the batch for the losses;
* :class:`LSTDQTrajectoryEstimator` (CartPole's linear policies): the reference code's first episode per
  trajectory, its Monte-Carlo returns, and LSTDQ weights of ``Q̂_r, Q̂_c``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from tensordict.utils import NestedKey

from torchrl_cmdp.estimators.advantages import ConstrainedGAE
from torchrl_cmdp.estimators.episodes import EpisodeCostWindow, FirstEpisodeReturns, MonteCarloReturns
from torchrl_cmdp.estimators.lstdq import LSTDQEstimator
from torchrl_cmdp.keys import KeyedModule
from torchrl_cmdp.transforms.tile_coding import TileCoder


class EpisodeEstimator(KeyedModule):
    """Per problem: :class:`MonteCarloReturns` of the episodes that ended in the batch, the dual step's
    ``cost_estimate`` ``Ĉ`` (:class:`EpisodeCostWindow`) and ``entropy`` (``−mean log π(a|s)`` of the collected
    actions; docs/neural.md §episodes). What an off-policy run estimates from its batch (its critics learn from the
    replay buffer, docs/off_policy.md §protocol).

    Args:
        gamma: discounts the reported ``discounted_return``.
        problem_shape: ``P``.
        n_constraints: ``K``.
        cost_window: batches of the running episode-cost window.
    """

    @dataclass
    class _AcceptedKeys:
        action_log_prob: NestedKey = "action_log_prob"
        cost_estimate: NestedKey = "cost_estimate"
        entropy: NestedKey = "entropy"

    _output_fields = ("cost_estimate", "entropy")
    #: the Monte-Carlo statistics it passes on (:class:`MonteCarloReturns`' names)
    statistics = ("discounted_return", "episode_return", "episode_cost", "episode_length", "episodes")

    @property
    def metric_keys(self) -> tuple[NestedKey, ...]:
        return (*self.statistics, self.tensor_keys.cost_estimate, self.tensor_keys.entropy)

    def __init__(self, gamma: float, problem_shape: tuple[int, ...], n_constraints: int, cost_window: int = 10) -> None:
        super().__init__()
        self.problem_shape = tuple(problem_shape)
        self.returns = MonteCarloReturns(gamma, problem_dims=len(self.problem_shape))
        self.cost_window = EpisodeCostWindow(self.problem_shape, n_constraints, cost_window)

    def forward(self, data: TensorDictBase) -> TensorDict:
        statistics = self.returns(data)
        cost_hat = self.cost_window(statistics)
        keys = self.tensor_keys
        entropy = -data.get(keys.action_log_prob).reshape(*self.problem_shape, -1).mean(-1)
        out = statistics.select(*self.statistics)
        out.set(keys.cost_estimate, cost_hat)
        out.set(keys.entropy, entropy.detach().to(torch.float64))
        return out

    def state_dict(self, *args, **kwargs) -> dict:  # type: ignore[override]
        """The cost window."""
        return self.cost_window.state_dict()

    def load_state_dict(self, state: dict, strict: bool = True, assign: bool = False):  # type: ignore[override]
        self.cost_window.load_state_dict(state)


class GAEEpisodeEstimator(EpisodeEstimator):
    """:class:`EpisodeEstimator`'s statistics, and ``gae`` writes the reward and cost advantages and value targets
    into the batch (docs/neural.md §episodes).

    Args:
        gae: the reward/cost advantage estimator (it holds the critics); its ``γ`` also discounts the reported
            ``discounted_return``.
        problem_shape: ``P``.
        n_constraints: ``K``.
        cost_window: batches of the running episode-cost window.
    """

    def __init__(
        self,
        gae: ConstrainedGAE,
        problem_shape: tuple[int, ...],
        n_constraints: int,
        cost_window: int = 10,
    ) -> None:
        super().__init__(gae.gamma, problem_shape, n_constraints, cost_window)
        self.gae = gae

    def forward(self, data: TensorDictBase) -> TensorDict:
        out = super().forward(data)
        self.gae(data)  # the critics are the primal update's: its state, not the estimator's
        return out


class LSTDQTrajectoryEstimator(KeyedModule):
    """The reference code's estimates on CartPole (docs/reference.md §3, §4), from ``N`` trajectories per problem
    collected from fresh resets (``[B, N, H]``):

    1. :class:`FirstEpisodeReturns`: each row's first episode without its terminating transition; its mean
       Monte-Carlo discounted returns are ``discounted_return`` (``V̂_r``, the reported Return) and
       ``cost_estimate`` (``V̂_c``, the dual step's input);
    2. the samples ``(φ(s, a), r, c, φ(s', a'))`` with ``a'`` the next action taken — at a truncation at the
       horizon a fresh ``a' ~ π_t(·|s')`` drawn from the problem's own stream, as the reference code does;
    3. :class:`LSTDQEstimator`: ``weights`` ``[B, d, 1 + K]`` of ``Q̂_r, Q̂_c``.

    Also returns the ``samples`` ``[B, N·H]`` (with their ``mask``, the collector's ``tile_indices`` and π_t's
    ``logits``) for the primal update, and ``finite``: whether a problem's weights, returns and action draws were
    finite.

    Args:
        actor: the collector's linear actor (:func:`~torchrl_cmdp.modules.linear.make_linear_actor` with seeds):
            its feature-and-logits module and its per-problem sampler draw the fresh ``a'``.
        coder: the tile coder of ``φ``.
        gamma: discount.
        ridge: LSTDQ's ridge (0: minimum-norm least squares, the reference code).
    """

    @dataclass
    class _AcceptedKeys:
        action: NestedKey = "action"
        tile_indices: NestedKey = "tile_indices"
        logits: NestedKey = "logits"
        next_observation: NestedKey = ("next", "observation")
        truncated: NestedKey = ("next", "truncated")
        cost_estimate: NestedKey = "cost_estimate"
        weights: NestedKey = "weights"
        samples: NestedKey = "samples"
        finite: NestedKey = "finite"

    _output_fields = ("cost_estimate", "weights", "samples", "finite")

    @property
    def metric_keys(self) -> tuple[NestedKey, ...]:
        return ("discounted_return", self.tensor_keys.cost_estimate, "episode_length")

    def __init__(self, actor: TensorDictSequential, coder: TileCoder, gamma: float, ridge: float = 0.0) -> None:
        super().__init__()
        # by reference: the trainer holds (and saves) the actor and its sampler's streams
        self.__dict__["actor"] = actor
        self.__dict__["sampler"] = actor[-1].module  # PerProblemCategorical
        self.coder = coder
        self.first_episodes = FirstEpisodeReturns(gamma)
        self.lstdq = LSTDQEstimator(coder.n_features, gamma, ridge)

    @torch.no_grad()
    def forward(self, data: TensorDictBase) -> TensorDict:
        keys, B = self.tensor_keys, data.shape[0]
        episodes = self.first_episodes(data)
        valid = episodes.get("mask")
        next_action = self._next_actions(data, valid)
        flat = data.reshape(B, -1)
        action, tile_indices = flat[keys.action], flat[keys.tile_indices]  # [B, M, A, T]: written by the actor
        samples = TensorDict(
            action=action,
            tile_indices=tile_indices,
            logits=flat[keys.logits],  # π_t's, as the actor computed them while collecting
            features=tile_indices.gather(
                -2, action.view(B, -1, 1, 1).expand(-1, -1, 1, tile_indices.shape[-1])
            ).squeeze(-2),
            next_features=self.coder(flat[keys.next_observation], next_action.reshape(B, -1)),
            next=TensorDict(
                reward=flat["next", "reward"].to(torch.float64),
                cost=flat["next", "cost"].to(torch.float64),
                batch_size=flat.shape,
            ),
            mask=valid.reshape(B, -1),
            batch_size=flat.shape,
        )
        weights = self.lstdq(samples).get(self.lstdq.tensor_keys.weights)
        returns = episodes.get("returns")  # [B, 1 + K]
        finite = ~self.sampler.nonfinite & torch.isfinite(weights).flatten(1).all(-1) & torch.isfinite(returns).all(-1)
        self.sampler.nonfinite.zero_()
        return TensorDict(
            {
                "discounted_return": returns[:, 0],
                keys.cost_estimate: returns[:, 1:],
                "episode_length": episodes.get("episode_length"),
                keys.weights: weights,
                keys.samples: samples,
                keys.finite: finite,
            },
            batch_size=[B],
        )

    def _next_actions(self, data: TensorDictBase, valid: torch.Tensor) -> torch.Tensor:
        """``a'`` of every step: the next action taken; at a kept truncated step a fresh draw of ``π_t(·|s')``."""
        keys = self.tensor_keys
        next_action = data[keys.action].roll(-1, -1)
        needs_fresh = (valid & data[keys.truncated][..., 0]).reshape(data.shape[0], -1)
        if not needs_fresh.any():
            return next_action
        # per problem, its (at most N) truncated steps, padded to a common count
        counts = needs_fresh.sum(-1)
        pick = needs_fresh.to(torch.int8).argsort(dim=-1, descending=True, stable=True)[:, : int(counts.max())]
        next_obs = data[keys.next_observation].flatten(1, -2)  # [B, N·H, obs]
        next_obs = next_obs.gather(1, pick.unsqueeze(-1).expand(-1, -1, next_obs.shape[-1]))
        logits = self.actor[0](TensorDict(observation=next_obs, batch_size=pick.shape))["logits"]
        fresh = self.sampler.sample_counts(logits, counts)
        flat_next = next_action.reshape(data.shape[0], -1)
        chosen = torch.where(needs_fresh.gather(1, pick), fresh, flat_next.gather(1, pick))
        return flat_next.scatter(1, pick, chosen).reshape(data.shape)
