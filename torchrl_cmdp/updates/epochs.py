"""The primal update of a neural policy: epochs of a TorchRL loss over minibatches, the seeds kept apart
(docs/neural.md §trainer, docs/conventions.md §seeds)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.objectives import LossModule

from torchrl_cmdp.keys import KeyedModule
from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.objectives.critics import ConstrainedCriticLoss
from torchrl_cmdp.optim.per_seed import PerSeedStep
from torchrl_cmdp.updates.base import SampledStepKeys, sampled_step_inputs
from torchrl_cmdp.updates.kl_stop import KLStop
from torchrl_cmdp.updates.minibatches import PerSeedMinibatches
from torchrl_cmdp.updates.seeds import NetworkSnapshot, SeedMasks, parameters_finite, per_seed_means
from torchrl_cmdp.updates.trust_region import TrustRegionStep
from torchrl_cmdp.utils import check_count


class LossEpochs(KeyedModule):
    """``A_L`` by ``lagrangian`` with the multipliers it is given, then ``epochs`` passes over per-seed minibatches
    of ``primal_loss`` (``SMDPOLoss``, ``ClipPPOLoss``, …) and ``critic_loss``, each stepped by its
    :class:`~torchrl_cmdp.optim.per_seed.PerSeedStep` (docs/neural.md §trainer) — or, with ``trust_region``, one
    trust-region step of the actor on the whole batch, the epochs then training the critics.

    :meth:`forward` is the loop, and ``recipes/safe_control.py`` (``train``) writes the same loop out of these
    parts: :meth:`begin` (``A_L``, the update's :class:`EpochsState`), the trust-region step as the one alternative,
    then :meth:`EpochsState.epochs` × :meth:`EpochsState.minibatches` of ``loss(minibatch)``,
    :meth:`EpochsState.per_seed` and the two :class:`~torchrl_cmdp.optim.per_seed.PerSeedStep` steps.

    A :class:`~torchrl_cmdp.updates.base.PrimalStep` of the on-policy trainer (input keys:
    :class:`~torchrl_cmdp.updates.base.SampledStepKeys`). The seeds never mix
    (docs/conventions.md §seeds): every minibatch keeps every seed (:class:`PerSeedMinibatches`), the losses run with
    ``reduction="none"`` and each seed's ``loss_*`` and ``kl_approx`` are the means over its own samples, so the
    step on their sum gives each seed the gradient of its own mean loss; a seed's actor stops on its own KL
    (:class:`~torchrl_cmdp.updates.kl_stop.KLStop`), and a seed whose loss or parameters stop being finite gets its
    networks of before the update back, is frozen and reported in ``diverged`` (the trainer isolates it;
    docs/conventions.md §divergence).

    Args:
        actor: the policy (its parameters are checked after each epoch).
        primal_loss: a TorchRL loss reading the Lagrangian advantage (``lagrangian``'s output key), with
            ``reduction="none"`` (per-sample ``loss_*`` and ``kl_approx``), or ``"mean"`` for a trust-region step.
        critic_loss: the critics' regression loss (``reduction="none"``).
        lagrangian: the advantage mixer.
        actor_step: the actor's per-seed optimiser step (``None`` with ``trust_region``).
        critic_step: the critics' per-seed optimiser step.
        samples_per_problem: ``N·T``, samples of each seed per iteration.
        epochs: passes over the batch per iteration (sMDPO's ``m``).
        minibatch_size: samples per seed in a minibatch; must divide ``samples_per_problem``.
        trust_region: the actor's trust-region step (instead of ``actor_step``).
        kl_stop: the per-seed KL stop (``None``: never).
        problem_dims: the number of leading seed dims (``len(P)``).
    """

    @dataclass
    class _AcceptedKeys(SampledStepKeys):
        pass

    def __init__(
        self,
        actor: TensorDictModuleBase,
        primal_loss: LossModule,
        critic_loss: ConstrainedCriticLoss | None,
        lagrangian: LagrangianAdvantage,
        actor_step: PerSeedStep | None,
        critic_step: PerSeedStep | None,
        *,
        samples_per_problem: int,
        epochs: int,
        minibatch_size: int,
        trust_region: TrustRegionStep | None = None,
        kl_stop: KLStop | None = None,
        problem_dims: int = 1,
        prefix: str = "",
    ) -> None:
        super().__init__()
        if (critic_loss is None) != (critic_step is None):
            raise ValueError("LossEpochs takes critic_loss and critic_step together (or neither: no critics here).")
        critic_loss = NoCritics() if critic_loss is None else critic_loss
        self.actor, self.primal_loss, self.critic_loss, self.lagrangian = actor, primal_loss, critic_loss, lagrangian
        if (actor_step is None) == (trust_region is None):
            raise ValueError("LossEpochs takes one of actor_step (epochs of the actor) and trust_region.")
        self.actor_step, self.critic_step, self.trust_region = actor_step, critic_step, trust_region
        self.epochs = check_count(epochs, "epochs")
        self.minibatches = PerSeedMinibatches(minibatch_size, samples_per_problem)
        self.kl_stop = KLStop() if kl_stop is None else kl_stop
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)
        self.prefix = prefix
        for name, loss in (("primal_loss", primal_loss), ("critic_loss", critic_loss)):
            wanted = "mean" if name == "primal_loss" and trust_region is not None else "none"
            if getattr(loss, "reduction", wanted) != wanted:
                raise ValueError(f"LossEpochs needs its {name} with reduction={wanted!r}, got {loss.reduction!r}.")

    @property
    def actor_optimizer(self) -> torch.optim.Optimizer:
        return (self.actor_step or self.trust_region).optimizer

    @property
    def stages(self) -> tuple[LossEpochs, ...]:
        """The update's stages, in order: this one (:class:`StagedUpdate` has several)."""
        return (self,)

    def seed_problems(self, seeds: Sequence[int]) -> None:
        """Seed each seed's minibatch order (one generator per seed, ``seeds`` flattened in seed order)."""
        self.minibatches.seed(seeds)

    def begin(
        self, data: TensorDictBase, estimates: TensorDictBase, multiplier: torch.Tensor, dead: torch.Tensor
    ) -> EpochsState:
        """``A_L`` of ``data [*P, N, T]`` with ``multiplier [*P, K]``, the batch flattened per seed (``[*P, M]``:
        for epochs, only the keys the losses read) and the update's state, which keeps the ``estimates`` (what a
        trust-region step reads); ``dead [*P]`` seeds are never stepped."""
        keys = self.lagrangian.tensor_keys
        problems = multiplier.shape[:-1]
        mixed = TensorDict(
            {
                keys.advantage: data.get(keys.advantage),
                keys.cost_advantage: data.get(keys.cost_advantage),
                keys.lagrange_multiplier: multiplier,
            },
            batch_size=problems,
        )
        data.set(keys.lagrangian_advantage, self.lagrangian(mixed).get(keys.lagrangian_advantage))
        flat = data.reshape(*problems, -1)
        if self.trust_region is None:  # the minibatches carry what the losses read (each gathered key costs a copy)
            advantage = getattr(self.primal_loss.tensor_keys, "advantage", keys.lagrangian_advantage)
            flat = flat.select(*self.primal_loss.in_keys, advantage, *self.critic_loss.in_keys, strict=False)
        prepare = getattr(self.primal_loss, "prepare", None)  # a loss that reads the policy as it is before the epochs
        if prepare is not None:
            prepare(flat)
        return EpochsState(self, flat, estimates, problems, data.shape[-1], dead.reshape(problems))

    def forward(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        """The loop of the class docstring on the ``batch`` with the ``lagrange_multiplier``; returns per seed the
        mean of every ``loss_*`` and ``kl_approx`` over its minibatches, ``epochs_run`` and ``diverged`` (the seeds
        whose loss or parameters stopped being finite in this update; ``dead`` ones are never stepped)."""
        data, estimates, multiplier, dead = sampled_step_inputs(self, tensordict)
        state = self.begin(data, estimates, multiplier, dead)
        if self.trust_region is not None:
            state.diagnostics = self.trust_region.step(state.batch, state.estimates, state.steps, state.masks.healthy)
        for _ in state.epochs():
            for minibatch in state.minibatches():
                critic_loss = self.critic_loss(minibatch)
                actor_loss = self.primal_loss(minibatch) if state.masks.actor.any() else None
                actor, critic = state.per_seed(actor_loss, critic_loss)
                if actor is not None:
                    self.actor_step.step(actor, state.masks.actor)
                if critic is not None:
                    self.critic_step.step(critic, state.masks.critic)
        return state.finish()

    def state_dict(self, *args, **kwargs) -> dict:  # type: ignore[override]
        """The critics and both optimisers (the actor's parameters are the trainer's ``actor`` state)."""
        state = {"actor_optimizer": self.actor_optimizer.state_dict()}
        if self.critic_step is not None:
            state.update(
                critics=self.critic_loss.state_dict(), critic_optimizer=self.critic_step.optimizer.state_dict()
            )
        return state

    def load_state_dict(self, state: dict, strict: bool = True, assign: bool = False):  # type: ignore[override]
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        if self.critic_step is not None:
            self.critic_loss.load_state_dict(state["critics"])
            self.critic_step.optimizer.load_state_dict(state["critic_optimizer"])


class EpochsState:
    """One update in progress (:meth:`LossEpochs.begin`): the flattened batch, the seeds' masks, the networks of
    before the update and the per-seed sums of the losses."""

    def __init__(
        self,
        update: LossEpochs,
        batch: TensorDictBase,
        estimates: TensorDictBase,
        problems: torch.Size,
        steps: int,
        dead: torch.Tensor,
    ) -> None:
        self.update, self.batch, self.estimates, self.problems, self.steps = update, batch, estimates, problems, steps
        self.masks = SeedMasks(dead, actor=update.trust_region is None)
        self.snapshot = NetworkSnapshot([*update.actor.parameters(), *update.critic_loss.parameters()])
        self.diagnostics: dict[str, torch.Tensor] = {}
        self.sums: dict[str, torch.Tensor] = {}
        self.counts = torch.zeros(problems, dtype=torch.float64)
        self.epochs_run = torch.zeros(problems, dtype=torch.long)
        self.epoch_kl = torch.zeros(problems, dtype=torch.float64)

    def epochs(self) -> Iterator[int]:
        """The epochs while some seed trains; after each, a seed with non-finite actor parameters diverges and the
        KL stop of ``kl_check="epoch"`` applies."""
        for epoch in range(self.update.epochs):
            if not self.masks.critic.any():
                return
            in_epoch = self.masks.critic.clone()
            self.epoch_kl = torch.zeros(self.problems, dtype=torch.float64)
            yield epoch
            self.masks.keep(parameters_finite(self.update.actor.parameters(), len(self.problems)))
            self.epochs_run += in_epoch & self.masks.healthy
            self.update.kl_stop.epoch(self.epoch_kl / len(self.update.minibatches), in_epoch, self.masks)

    def minibatches(self) -> Iterator[TensorDictBase]:
        """This epoch's ``[*P, minibatch_size]`` minibatches, each seed in its own order."""
        return self.update.minibatches(self.batch, self.problems)

    def per_seed(
        self, actor_loss: TensorDictBase | None, critic_loss: TensorDictBase
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """The losses' outputs on a minibatch as per-seed totals ``[*P]`` (each ``loss_*`` the mean over the seed's
        samples; ``None``: no actor loss, or no critics in this stage); before they step, the minibatch KL stop and
        the non-finite seeds leave the masks, and the losses are added to the seeds' sums."""
        critic = per_seed_means(critic_loss, self.problems)
        actor = {} if actor_loss is None else per_seed_means(actor_loss, self.problems)
        kl = actor.pop("kl_approx", torch.zeros(self.problems, dtype=torch.float64))
        self.update.kl_stop.minibatch(kl, self.masks)
        self.masks.keep_finite(actor, critic)
        actor_ran = self.masks.actor.clone() if actor else torch.zeros_like(self.masks.actor)
        critic_ran = self.masks.critic.clone()
        for ran, values in ((actor_ran, {**actor, "kl_approx": kl}), (critic_ran, critic)):
            if ran.any():
                for key, value in values.items():
                    total = self.sums.get(key, torch.zeros(self.problems, dtype=torch.float64))
                    self.sums[key] = total + torch.where(ran, value.detach().double(), 0.0)
        self.counts += critic_ran.double()
        self.epoch_kl += torch.where(actor_ran, kl.detach().double(), 0.0)
        return (sum(actor.values()) if actor else None), (sum(critic.values()) if critic else None)

    def finish(self) -> dict[str, torch.Tensor]:
        """Per seed the mean of every loss over its minibatches, ``epochs_run``, the trust region's diagnostics (each
        named with the update's ``prefix``) and ``diverged``; a diverged seed gets its networks of before the update
        back."""
        out = {key: value / self.counts.clamp_min(1.0) for key, value in self.sums.items()}
        out["epochs_run"] = self.epochs_run
        out.update(self.diagnostics)
        out = {f"{self.update.prefix}{key}": value for key, value in out.items()}
        out["diverged"] = self.masks.diverged
        if out["diverged"].any():  # its last finite networks stay, frozen
            self.snapshot.restore(out["diverged"])
        return out


class NoCritics(nn.Module):
    """The critics of a stage that trains none (CUP's projection): no parameters, no keys, no loss."""

    in_keys: list = []
    reduction = "none"

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        return TensorDict(batch_size=[])


class StagedUpdate(KeyedModule):
    """A primal step in stages, each a :class:`LossEpochs` run on the same batch after the one before (CUP: the
    reward step, then the projection; docs/algorithms.md §CUP). A seed that diverges in a stage sits out the later
    ones; the diagnostics are the stages' (each named with its ``prefix``), ``diverged`` any stage's.

    Args:
        stages: the updates in order (each its own ``prefix``: their diagnostics must not collide).
    """

    @dataclass
    class _AcceptedKeys(SampledStepKeys):
        pass

    def __init__(self, *stages: LossEpochs) -> None:
        super().__init__()
        if len({stage.prefix for stage in stages}) != len(stages):
            raise ValueError("StagedUpdate's stages need distinct prefixes (their diagnostics would collide).")
        self.stage_list = nn.ModuleList(stages)

    @property
    def stages(self) -> tuple[LossEpochs, ...]:
        return tuple(self.stage_list)

    def seed_problems(self, seeds: Sequence[int]) -> None:
        """Each stage's minibatch orders from ``(seed, stage)``."""
        for i, stage in enumerate(self.stages):
            stage.seed_problems([s if i == 0 else hash((int(s), i)) % (2**31 - 1) for s in seeds])

    def forward(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        keys = self.tensor_keys
        dead = tensordict.get(keys.dead)
        diagnostics: dict[str, torch.Tensor] = {}
        diverged = torch.zeros_like(dead)
        for stage in self.stages:
            result = dict(stage(tensordict.clone(False).set(keys.dead, dead | diverged)))
            diverged = diverged | result.pop("diverged")
            diagnostics.update(result)
        return {**diagnostics, "diverged": diverged}

    def state_dict(self, *args, **kwargs) -> dict:  # type: ignore[override]
        return {f"stage_{i}": stage.state_dict() for i, stage in enumerate(self.stages)}

    def load_state_dict(self, state: dict, strict: bool = True, assign: bool = False):  # type: ignore[override]
        for i, stage in enumerate(self.stages):
            stage.load_state_dict(state[f"stage_{i}"])
