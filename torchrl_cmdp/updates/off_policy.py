"""The primal step of an off-policy method: the batch into the replay buffer, then ``updates`` gradient steps on
minibatches drawn from it, every seed at once (docs/off_policy.md §update)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import TensorDictReplayBuffer
from torchrl.objectives import SoftUpdate

from torchrl_cmdp.data.replay import as_elements
from torchrl_cmdp.objectives.sac_lagrangian import SACLagrangianLoss
from torchrl_cmdp.optim.per_seed import PerSeedStep
from torchrl_cmdp.updates.seeds import SeedMasks
from torchrl_cmdp.utils import as_hyperparameter, check_count


class ReplayUpdate(nn.Module):
    """``extend`` a collected batch into TorchRL's replay buffer; between :meth:`start` and :meth:`finish` of an
    iteration, ``step`` takes gradient steps, each on a ``[P, batch]`` sample: the critics' step (``loss_qvalue +
    loss_cost_qvalue``), then every ``policy_delay``-th time the actor's (and the temperature's) on the critics just
    stepped, then TorchRL's ``SoftUpdate`` of the target critics (OmniSafe's order; docs/off_policy.md §update).
    Each step is a
    :class:`~torchrl_cmdp.optim.per_seed.PerSeedStep`: a seed's gradient is its own, clipped alone, and a seed
    isolated (or whose loss stops being finite) is not stepped.

    Args:
        loss: the :class:`~torchrl_cmdp.objectives.SACLagrangianLoss`.
        replay: the buffer (:func:`~torchrl_cmdp.data.make_replay_buffer`).
        actor_step, critic_step: the actor's and the critics' per-seed steps; ``alpha_step``: the temperature's
            (``None``: a fixed ``α``).
        tau: ``SoftUpdate``'s ``τ ∈ (0, 1]`` (``θ' ← (1 − τ) θ' + τ θ``).
        policy_delay: the critics' steps per actor step (≥ 1).
    """

    def __init__(
        self,
        loss: SACLagrangianLoss,
        replay: TensorDictReplayBuffer,
        actor_step: PerSeedStep,
        critic_step: PerSeedStep,
        alpha_step: PerSeedStep | None,
        *,
        tau: float,
        policy_delay: int = 1,
    ) -> None:
        super().__init__()
        self.loss, self.replay = loss, replay
        self.actor_step, self.critic_step, self.alpha_step = actor_step, critic_step, alpha_step
        self.tau = float(as_hyperparameter(tau, "tau", high=1.0, high_inclusive=True))
        self.target_update = SoftUpdate(loss, tau=self.tau)
        self.policy_delay = check_count(policy_delay, "policy_delay")
        self.steps = 0

    def seed_problems(self, seeds: Sequence[int]) -> None:
        """Each seed's action noise and replay indices of the coming updates, from its own seed."""
        self.loss.noise.seed_problems(seeds)
        self.replay.sampler.seed_problems([hash((int(s), 1)) % (2**31 - 1) for s in seeds])

    def extend(self, batch: TensorDictBase) -> None:
        """The transitions of ``batch [P, N, T]`` into the buffer (``N·T`` elements of batch ``[P]``)."""
        self.replay.extend(as_elements(batch.select(*self.loss.in_keys)))  # what a transition keeps: the loss's inputs

    def start(self, dead: torch.Tensor) -> None:
        """A new iteration's steps: the seeds ``dead [P]`` are never stepped; the diagnostics start afresh."""
        self.masks = SeedMasks(dead)
        self.sums: dict[str, torch.Tensor] = {}
        self.counts: dict[str, int] = {}
        self.latest: dict[str, torch.Tensor] = {}

    def step(self, updates: int, multiplier: torch.Tensor) -> None:
        """``updates`` gradient steps with ``λ = multiplier [P, K]`` (after :meth:`start`)."""
        masks = self.masks
        for _ in range(updates):
            sample = self.replay.sample()
            lam = multiplier.unsqueeze(1).expand(*sample.shape, multiplier.shape[-1])  # [P, B, K]: each sample's λ
            sample.set(self.loss.tensor_keys.lagrange_multiplier, lam)
            critic = self.loss.critic_losses(sample)
            masks.keep_finite(dict(critic.items()))
            self.critic_step.step(critic["loss_qvalue"] + critic["loss_cost_qvalue"], masks.critic)
            self._record(critic)
            self.steps += 1
            if self.steps % self.policy_delay:
                continue
            actor = self.loss.actor_losses(sample)
            masks.keep_finite({k: actor[k] for k in ("loss_actor", "loss_alpha")})
            self.actor_step.step(actor["loss_actor"], masks.actor)
            if self.alpha_step is not None:
                self.alpha_step.step(actor["loss_alpha"], masks.actor)
            self.target_update.step()
            self._record(actor)

    def finish(self) -> dict[str, torch.Tensor]:
        """Each seed's mean losses, ``alpha``, ``actor_entropy`` and ``cost_action_value`` over the iteration's steps,
        and ``diverged [P]``."""
        means = {key: value / self.counts[key] for key, value in self.sums.items()}
        return {**means, "diverged": self.masks.diverged}

    def _record(self, values: TensorDictBase) -> None:
        for key, value in values.items():
            value = value.detach().to(torch.float64)
            self.sums[key] = self.sums.get(key, 0.0) + value
            self.counts[key] = self.counts.get(key, 0) + 1
            self.latest[key] = value

    def state_dict(self, *args, **kwargs) -> dict:  # type: ignore[override]
        """The loss (critics, their targets, the temperature, the noise streams), the optimisers, the step count and
        the buffer's contents with its write cursor and sampler streams."""
        n = len(self.replay)
        return {
            "loss": self.loss.state_dict(),
            "optimizers": {name: step.optimizer.state_dict() for name, step in self._steps().items()},
            "steps": self.steps,
            "replay": {
                "elements": self.replay.storage[:n].select(*self.loss.in_keys).clone() if n else None,
                "writer": self.replay.writer.state_dict(),
                "sampler": self.replay.sampler.state_dict(),
            },
        }

    def load_state_dict(self, state: dict, strict: bool = True, assign: bool = False):  # type: ignore[override]
        self.loss.load_state_dict(state["loss"])
        for name, step in self._steps().items():
            step.optimizer.load_state_dict(state["optimizers"][name])
        self.steps = int(state["steps"])
        replay = state["replay"]
        self.replay.empty()
        if replay["elements"] is not None:
            self.replay.extend(replay["elements"])
        self.replay.writer.load_state_dict(replay["writer"])
        self.replay.sampler.load_state_dict(replay["sampler"])

    def _steps(self) -> dict[str, PerSeedStep]:
        steps = {"actor": self.actor_step, "critic": self.critic_step}
        return steps if self.alpha_step is None else {**steps, "alpha": self.alpha_step}


def updates_per_batch(utd_ratio: float, frames_per_seed: int) -> int:
    """The gradient steps after a batch of ``frames_per_seed`` transitions per seed: ``round(utd_ratio · frames)``,
    at least 1 (``utd_ratio > 0``)."""
    utd = float(as_hyperparameter(utd_ratio, "utd_ratio"))
    return max(1, int(math.floor(utd * frames_per_seed + 0.5)))
