"""Monte-Carlo episode statistics of a collected batch, and the episode-cost estimate of the dual step.

(docs/neural.md §episodes)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn

from torchrl_cmdp.keys import KeyedModule
from torchrl_cmdp.utils import as_hyperparameter, check_count


class MonteCarloReturns(KeyedModule):
    """Per problem, the mean over the episodes that **ended** in a ``[*P, N, T]`` batch (time last) of

    * ``discounted_return``: ``Σ_t γ^t r_t`` from the episode's first step (the CartPole recipe's Return),
    * ``episode_return``: ``Σ_t r_t``, ``episode_cost``: ``Σ_t c_t`` (``[*P, K]``), ``episode_length``;

    plus ``episodes`` (their number) and ``unfinished_cost`` (the mean cost so far of the episodes still
    running at the end of the batch). ``problem_dims`` is the number of leading problem (seed) dims: 0 (the
    default) for a plain collector batch ``[N, T]`` or ``[T]`` of one problem, 1 for the recipe's ``[seeds, N, T]``.
    An episode that began before the batch would be counted from the batch's first step: collect with
    ``reset_at_each_iter=True`` so that none does. Means are NaN where no episode ended. Vectorised: episodes are
    numbered by a cumulative sum of the starts and summed by ``scatter_add``.
    """

    @dataclass
    class _AcceptedKeys:
        reward: NestedKey = "reward"
        cost: NestedKey = "cost"
        done: NestedKey = "done"

    def __init__(self, gamma: float = 0.99, problem_dims: int = 0) -> None:
        super().__init__()
        self.gamma = float(as_hyperparameter(gamma, "gamma", high=1.0, high_inclusive=True))
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        nxt = tensordict.get("next")
        reward = nxt.get(self.tensor_keys.reward).to(torch.float64)[..., 0]
        cost = nxt.get(self.tensor_keys.cost).to(torch.float64)
        done = nxt.get(self.tensor_keys.done)[..., 0]
        if tensordict.batch_dims < self.problem_dims + 1:
            raise ValueError(
                f"MonteCarloReturns(problem_dims={self.problem_dims}) reads a batch [*P, (N,) T] with "
                f"{self.problem_dims} problem dim(s) and time last; got batch {list(tensordict.shape)} (a plain "
                "collector batch [N, T] or [T] is problem_dims=0)."
            )
        problems = tensordict.shape[: self.problem_dims]
        T, K = done.shape[-1], cost.shape[-1]
        rows = done.reshape(-1, T)
        R = rows.shape[0]
        device = rows.device
        t = torch.arange(T, device=device).expand(R, T)
        starts = torch.ones_like(rows)
        starts[:, 1:] = rows[:, :-1]
        episode = starts.long().cumsum(-1) - 1  # [R, T]: index of the episode each step belongs to
        first_step = torch.where(starts, t, 0).cummax(-1).values
        discount = self.gamma ** (t - first_step).to(torch.float64)
        signals = torch.cat(
            [
                (discount * reward.reshape(R, T)).unsqueeze(-1),
                reward.reshape(R, T, 1),
                cost.reshape(R, T, K),
                torch.ones(R, T, 1, dtype=torch.float64, device=device),
            ],
            -1,
        )  # [R, T, 3 + K]
        sums = torch.zeros_like(signals).scatter_add_(1, episode.unsqueeze(-1).expand_as(signals), signals)
        ended = (
            torch.zeros(R, T, dtype=torch.float64, device=device).scatter_add_(1, episode, rows.to(torch.float64)) > 0
        )
        last = episode[:, -1]
        running = torch.zeros(R, T, dtype=torch.bool, device=device)
        running[torch.arange(R, device=device), last] = ~rows[:, -1]
        n_ended = ended.reshape(*problems, -1).sum(-1)
        totals = (sums * ended.unsqueeze(-1)).reshape(*problems, -1, sums.shape[-1]).sum(-2)
        mean = totals / n_ended.unsqueeze(-1)
        unfinished = (sums[..., 2 : 2 + K] * running.unsqueeze(-1)).reshape(*problems, -1, K).sum(-2)
        n_running = running.reshape(*problems, -1).sum(-1).clamp_min(1).unsqueeze(-1)
        return TensorDict(
            discounted_return=mean[..., 0],
            episode_return=mean[..., 1],
            episode_cost=mean[..., 2 : 2 + K],
            episode_length=mean[..., -1],
            episodes=n_ended,
            episode_cost_sum=totals[..., 2 : 2 + K],
            unfinished_cost=unfinished / n_running,
            batch_size=problems,
        )


class FirstEpisodeReturns(KeyedModule):
    """The reference code's trajectory handling (docs/reference.md §3, §4) of a ``[*P, N, H]`` batch collected
    from fresh resets, one row per trajectory: each row keeps its **first** episode **without its terminating
    transition** (a truncation at the horizon is kept), and the problem's Monte-Carlo estimate is the mean over
    its ``N`` rows of ``Σ_t γ^t x_t`` over the kept steps, for ``x`` the reward and each cost.

    Writes, batch ``[*P]``: ``mask`` ``[*P, N, H]`` (the kept steps), ``returns`` ``[*P, 1 + K]`` (the reward's
    then each constraint's) and ``episode_length`` (the mean number of kept steps per row).
    """

    @dataclass
    class _AcceptedKeys:
        reward: NestedKey = ("next", "reward")
        cost: NestedKey = ("next", "cost")
        done: NestedKey = ("next", "done")
        terminated: NestedKey = ("next", "terminated")
        step_count: NestedKey = "step_count"
        mask: NestedKey = "mask"
        returns: NestedKey = "returns"
        episode_length: NestedKey = "episode_length"

    _output_fields = ("mask", "returns", "episode_length")

    def __init__(self, gamma: float) -> None:
        super().__init__()
        self.gamma = float(as_hyperparameter(gamma, "gamma", high=1.0, high_inclusive=True))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        done = tensordict.get(keys.done)[..., 0]
        after_first = (done.cumsum(-1) - done.long()) > 0  # steps after the row's first episode ended
        kept = ~after_first & ~tensordict.get(keys.terminated)[..., 0]
        discount = self.gamma ** tensordict.get(keys.step_count)[..., 0].to(torch.float64)
        signals = torch.cat([tensordict.get(keys.reward), tensordict.get(keys.cost)], -1).to(torch.float64)
        returns = (kept.unsqueeze(-1) * discount.unsqueeze(-1) * signals).sum(-2).mean(-2)
        return TensorDict(
            {
                keys.mask: kept,
                keys.returns: returns,
                keys.episode_length: kept.sum(-1).to(torch.float64).mean(-1),
            },
            batch_size=tensordict.shape[:-2],
        )


class EpisodeCostWindow(nn.Module):
    """The dual step's ``Ĉ_k``: the mean episode cost over the episodes that ended in the batch; when none
    ended, over the last ``window`` batches that had some; when none ever did, the unfinished episodes' cost so
    far (a lower bound). Its ring of per-batch sums and counts is in ``state_dict()`` (exact resume).
    """

    def __init__(self, problem_shape: tuple[int, ...], n_constraints: int, window: int = 10) -> None:
        super().__init__()
        self.window = check_count(window, "cost window")
        self.register_buffer("sums", torch.zeros(self.window, *problem_shape, n_constraints, dtype=torch.float64))
        self.register_buffer("counts", torch.zeros(self.window, *problem_shape, dtype=torch.float64))
        self.register_buffer("position", torch.zeros((), dtype=torch.long))

    @torch.no_grad()
    def forward(self, statistics: TensorDictBase) -> torch.Tensor:
        count = statistics.get("episodes").to(torch.float64)
        i = int(self.position) % self.window
        self.sums[i] = statistics.get("episode_cost_sum")
        self.counts[i] = count
        self.position += 1
        batch = statistics.get("episode_cost")
        windowed = self.sums.sum(0) / self.counts.sum(0).unsqueeze(-1)
        estimate = torch.where(count.unsqueeze(-1) > 0, batch, windowed)
        return torch.where(torch.isfinite(estimate), estimate, statistics.get("unfinished_cost"))
