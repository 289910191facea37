"""The primal update of a neural policy: epochs of a TorchRL loss over minibatches, the seeds kept apart
(docs/neural.md §trainer, docs/conventions.md §seeds)."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives import LossModule

from torchrl_cmdp.keys import KeyedModule
from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.objectives.critics import ConstrainedCriticLoss
from torchrl_cmdp.optim.adam import ProblemAdam
from torchrl_cmdp.optim.cpo import CPOStep
from torchrl_cmdp.optim.natural_gradient import NaturalGradient
from torchrl_cmdp.updates.base import SampledStepKeys, sampled_step_inputs
from torchrl_cmdp.utils import TrainingDivergedError, as_hyperparameter, check_count


class LossEpochs(KeyedModule):
    """``A_L`` by ``lagrangian`` with the multipliers it is given, then ``epochs`` passes over minibatches of
    ``primal_loss`` (``SMDPOLoss``, ``ClipPPOLoss``, …) and ``critic_loss``, each with its optimiser, per-problem
    gradient clipping and an optional per-problem KL early stop (docs/neural.md §trainer).

    A :class:`~torchrl_cmdp.updates.base.PrimalStep` of the on-policy trainer (input keys:
    :class:`~torchrl_cmdp.updates.base.SampledStepKeys`). The problems (seeds) of the
    batch never mix (docs/conventions.md §seeds): every minibatch keeps every problem (``[*P, mb]``), each problem
    drawing its own order from its own generator (:meth:`seed_problems`; TorchRL's samplers draw one index set for
    the whole storage, which would tie the seeds' orders together); the losses run with ``reduction="none"`` and each
    problem's ``loss_*`` and ``kl_approx`` are the means over its own samples, so the step on their sum gives each
    problem the gradient of its own mean loss; a problem's actor stops on its own KL, and a problem whose loss or
    parameters stop being finite is frozen and reported in ``diverged`` (the trainer isolates it; docs/conventions.md
    §divergence). Frozen and stopped problems keep their parameters and optimiser state bit for bit
    (:func:`masked_step`).

    Args:
        actor: the policy (its parameters are checked after each epoch).
        primal_loss: a TorchRL loss reading the Lagrangian advantage (``lagrangian``'s output key), with
            ``reduction="none"`` (per-sample ``loss_*`` and ``kl_approx``) unless the actor optimiser is a
            trust-region step (which reads its per-problem ``surrogate``).
        critic_loss: the critics' regression loss (``reduction="none"``).
        lagrangian: the advantage mixer.
        actor_optimizer, critic_optimizer: optimisers over the actor's and the critics' parameters
            (:class:`~torchrl_cmdp.optim.ProblemAdam` keeps one step count per problem).
        samples_per_problem: ``N·T``, samples of each problem per iteration.
        epochs: passes over the batch per iteration (sMDPO's ``m``).
        minibatch_size: samples per problem in a minibatch; must divide ``samples_per_problem``.
        problem_dims: the number of leading problem dims (``len(P)``).
        max_grad_norm: per-problem gradient clipping (``inf``: none).
        target_kl: a problem stops once its KL exceeds it (``None``: never).
        kl_check: ``"epoch"`` (after each epoch, its mean ``kl_approx``: the problem's actor and critics stop, as
            OmniSafe's loop breaks) or ``"minibatch"`` (before each actor step: the actor stops as soon as a
            minibatch's ``kl_approx`` from ``π_t`` exceeds ``target_kl``, the critics finish their epochs; for
            steps with no learning rate to bound them, e.g. coin betting).
        cost_estimate_key, episode_length_key: the estimates' ``Ĉ`` and mean episode length (a CPO step's).

    A :class:`~torchrl_cmdp.optim.NaturalGradient` actor optimiser takes one trust-region step on the whole batch
    instead (its loss's per-problem ``surrogate`` and ``kl``); the epochs then train the critics.
    """

    @dataclass
    class _AcceptedKeys(SampledStepKeys):
        pass

    def __init__(
        self,
        actor: TensorDictModuleBase,
        primal_loss: LossModule,
        critic_loss: ConstrainedCriticLoss,
        lagrangian: LagrangianAdvantage,
        actor_optimizer: torch.optim.Optimizer,
        critic_optimizer: torch.optim.Optimizer,
        *,
        samples_per_problem: int,
        epochs: int,
        minibatch_size: int,
        problem_dims: int = 1,
        max_grad_norm: float = math.inf,
        target_kl: float | None = None,
        kl_check: str = "epoch",
        cost_estimate_key: str = "cost_estimate",
        episode_length_key: str = "episode_length",
    ) -> None:
        super().__init__()
        self.actor, self.primal_loss, self.critic_loss, self.lagrangian = actor, primal_loss, critic_loss, lagrangian
        self.actor_optimizer, self.critic_optimizer = actor_optimizer, critic_optimizer
        self.epochs = check_count(epochs, "epochs")
        self.minibatch_size = check_count(minibatch_size, "minibatch_size")
        self.samples_per_problem = check_count(samples_per_problem, "samples_per_problem")
        if self.samples_per_problem % self.minibatch_size:
            raise ValueError(
                f"minibatch_size ({self.minibatch_size}) must divide the samples per problem and iteration "
                f"(envs × steps_per_env = {self.samples_per_problem})."
            )
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)
        self.max_grad_norm = float(as_hyperparameter(max_grad_norm, "max_grad_norm", high_inclusive=True))
        self.target_kl = None if target_kl is None else float(as_hyperparameter(target_kl, "target_kl"))
        if kl_check not in ("epoch", "minibatch"):
            raise ValueError(f"kl_check must be 'epoch' or 'minibatch', got {kl_check!r}.")
        self.kl_check = kl_check
        self.cost_estimate_key, self.episode_length_key = cost_estimate_key, episode_length_key
        self.trust_region = isinstance(actor_optimizer, NaturalGradient)
        for name, loss in (("primal_loss", primal_loss), ("critic_loss", critic_loss)):
            wanted = "mean" if name == "primal_loss" and self.trust_region else "none"
            if getattr(loss, "reduction", wanted) != wanted:
                raise ValueError(f"LossEpochs needs its {name} with reduction={wanted!r}, got {loss.reduction!r}.")
        self.generators: list[torch.Generator] = []

    def seed_problems(self, seeds: Sequence[int]) -> None:
        """Seed each problem's minibatch order (one generator per problem, ``seeds`` flattened in problem order)."""
        self.generators = [torch.Generator().manual_seed(int(s)) for s in seeds]

    def forward(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        """Mix the advantages of the ``batch`` with the ``lagrange_multiplier``, then run the epochs; returns per
        problem the mean of every ``loss_*`` and ``kl_approx`` over its minibatches, ``epochs_run`` and ``diverged``
        (the problems whose loss or parameters stopped being finite in this update; ``dead`` ones are never
        stepped)."""
        data, estimates, multiplier, dead = sampled_step_inputs(self, tensordict)
        keys = self.lagrangian.tensor_keys
        problems = multiplier.shape[:-1]
        mixed = TensorDict(
            {
                keys.advantage: data.get(keys.advantage),
                keys.cost_advantage: data.get(keys.cost_advantage),
                keys.multiplier: multiplier,
            },
            batch_size=problems,
        )
        data.set(keys.lagrangian_advantage, self.lagrangian(mixed).get(keys.lagrangian_advantage))
        flat = data.reshape(*problems, -1)
        if not self.trust_region:  # the minibatches carry what the losses read (each gathered key costs a copy)
            advantage = getattr(self.primal_loss.tensor_keys, "advantage", keys.lagrangian_advantage)
            needed = (*self.primal_loss.in_keys, advantage, *self.critic_loss.in_keys)
            flat = flat.select(*needed, strict=False)
        healthy = ~dead.reshape(problems)
        networks = [*self.actor.parameters(), *self.critic_loss.parameters()]
        before = [p.detach().clone() for p in networks]  # a problem that diverges gets these back
        diagnostics: dict[str, torch.Tensor] = {}
        if self.trust_region:  # one natural-gradient (or CPO) step on the whole batch; the epochs train the critics
            diagnostics = self._trust_region_step(flat, estimates, data.shape[-1], healthy)
        actor_on = healthy & (not self.trust_region)  # the problems whose actor still steps
        critic_on = healthy.clone()
        sums: dict[str, torch.Tensor] = {}
        counts = torch.zeros(problems, dtype=torch.float64)
        epochs_run = torch.zeros(problems, dtype=torch.long)
        batches = self.samples_per_problem // self.minibatch_size
        for _ in range(self.epochs):
            if not critic_on.any():
                break
            in_epoch = critic_on.clone()
            epoch_kl = torch.zeros(problems, dtype=torch.float64)
            for minibatch in self._minibatches(flat, problems):
                critic_loss = self._per_problem(self.critic_loss(minibatch), problems)
                actor_loss = self._per_problem(self.primal_loss(minibatch), problems) if actor_on.any() else {}
                kl = actor_loss.pop("kl_approx", torch.zeros(problems, dtype=torch.float64))
                if self.kl_check == "minibatch" and self.target_kl is not None:
                    actor_on = actor_on & ~(kl > self.target_kl)  # π has left the region around π_t: critics only
                newly = (actor_on | critic_on) & ~(_finite(actor_loss, problems) & _finite(critic_loss, problems))
                healthy, actor_on, critic_on = healthy & ~newly, actor_on & ~newly, critic_on & ~newly
                actor_ran = actor_on.clone() if actor_loss else torch.zeros_like(actor_on)
                critic_ran = critic_on.clone()
                if actor_loss:
                    self._optimise(self.actor_optimizer, sum(actor_loss.values()), actor_ran)
                self._optimise(self.critic_optimizer, sum(critic_loss.values()), critic_ran)
                for ran, values in ((actor_ran, {**actor_loss, "kl_approx": kl}), (critic_ran, critic_loss)):
                    if not ran.any():
                        continue
                    for key, value in values.items():
                        total = sums.get(key, torch.zeros(problems, dtype=torch.float64))
                        sums[key] = total + torch.where(ran, value.detach().double(), 0.0)
                counts += critic_ran.double()
                epoch_kl += torch.where(actor_ran, kl.detach().double(), 0.0)
            actor_finite = _params_finite(self.actor.parameters(), len(problems))
            healthy, actor_on, critic_on = healthy & actor_finite, actor_on & actor_finite, critic_on & actor_finite
            epochs_run += in_epoch & healthy
            if self.kl_check == "epoch" and self.target_kl is not None:
                stop = in_epoch & (epoch_kl / batches > self.target_kl)
                actor_on, critic_on = actor_on & ~stop, critic_on & ~stop
        out = {key: value / counts.clamp_min(1.0) for key, value in sums.items()}
        out["epochs_run"] = epochs_run
        out.update(diagnostics)
        out["diverged"] = ~healthy & ~dead.reshape(problems)
        if not problems and bool(out["diverged"]):
            raise TrainingDivergedError("a non-finite loss or actor parameter.")
        if out["diverged"].any():  # its last finite networks stay, frozen
            n = len(problems)
            with torch.no_grad():
                for p, old in zip(networks, before, strict=True):
                    p.copy_(torch.where(out["diverged"].reshape(*problems, *([1] * (p.ndim - n))), old, p))
        return out

    def _minibatches(self, flat: TensorDictBase, problems: torch.Size):
        """``[*P, mb]`` minibatches of ``flat [*P, M]``: one permutation of ``M`` per problem, from its generator. The
        samples are gathered in that order once per epoch and the minibatches are its consecutive slices."""
        n_problems = max(math.prod(problems), 1)
        if len(self.generators) != n_problems:
            raise ValueError(
                f"LossEpochs has {len(self.generators)} problem generators for {n_problems} problems: call "
                "seed_problems(seeds) first."
            )
        M = flat.shape[-1]
        order = torch.stack([torch.randperm(M, generator=g) for g in self.generators])  # [n_problems, M]
        rows = torch.arange(n_problems).unsqueeze(-1)
        shuffled = flat.reshape(n_problems, M)[rows, order]
        for start in range(0, M, self.minibatch_size):
            yield shuffled[:, start : start + self.minibatch_size].reshape(*problems, -1)

    def _per_problem(self, losses: TensorDictBase, problems: torch.Size) -> dict[str, torch.Tensor]:
        """Each ``loss_*`` and ``kl_approx`` entry (per sample, led by the problems) as its mean per problem."""
        n = len(problems)
        return {
            key: value.reshape(*problems, -1).mean(-1) if value.ndim > n else value.reshape(problems)
            for key, value in losses.items()
            if isinstance(key, str) and (key.startswith("loss_") or key == "kl_approx")
        }

    def _trust_region_step(
        self, batch: TensorDictBase, estimates: TensorDictBase, horizon: int, healthy: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """The natural-gradient step on the whole batch ``[*P, M]`` (GDA, docs/algorithms.md §GDA): the loss's
        per-problem ``surrogate`` and its mean KL from the policy before the step. A :class:`CPOStep` also gets the
        linearised episode costs ``T · mean_i r_i (−σ_k) Ā_{c,k,i}`` (centred cost advantages; ``T`` the mean
        episode length of the estimates or ``horizon``, the steps per env of the batch: :meth:`CPOStep.horizon`)
        and the violations ``Ĉ − d`` of the estimates (docs/algorithms.md §CPO).
        Problems not ``healthy`` keep their parameters."""
        loss, optimizer = self.primal_loss, self.actor_optimizer
        *closures, fisher = loss.trust_region_closures(batch, optimizer.fisher_subsample)  # Fv on every k-th sample
        with frozen(optimizer, ~healthy):
            if isinstance(optimizer, CPOStep):
                constraints = self.lagrangian.constraints
                n = self.problem_dims
                cost_adv = batch.get(self.lagrangian.tensor_keys.cost_advantage)
                cost_adv = cost_adv - cost_adv.mean(tuple(range(n, cost_adv.ndim - 1)), keepdim=True)
                cost_like = cost_adv * -constraints.signs(cost_adv)  # a utility's advantage counts against it
                violation = constraints.violation(estimates.get(self.cost_estimate_key).to(cost_adv))
                T = optimizer.horizon(estimates.get(self.episode_length_key), horizon).to(cost_adv).unsqueeze(-1)
                result = optimizer.step(
                    *closures, lambda: T * loss.ratio_weighted_mean(batch, cost_like), violation, fisher
                )
            else:
                result = optimizer.step(*closures, fisher)
        out = {
            "kl_approx": result["kl"].double(),
            "step_fraction": result["step_fraction"].double(),
            "step_accepted": result["accepted"].long(),
        }
        if "recovery" in result:
            out["recovery_step"] = result["recovery"].long()
        return out

    def _optimise(self, optimizer: torch.optim.Optimizer, per_problem_loss: torch.Tensor, active: torch.Tensor) -> None:
        """A step on ``Σ_p loss_p`` for the ``active`` problems: each gets the gradient of its own mean loss, clipped
        to its own norm; the others are left as they were (:func:`masked_step`). No active problem: no step."""
        if not active.any():
            return
        optimizer.zero_grad(set_to_none=True)
        per_problem_loss.sum().backward()
        params = [p for group in optimizer.param_groups for p in group["params"]]
        if math.isfinite(self.max_grad_norm):
            clip_grad_norm_per_problem(params, self.max_grad_norm, self.problem_dims)
        masked_step(optimizer, active)

    def state_dict(self, *args, **kwargs) -> dict:  # type: ignore[override]
        """The critics and both optimisers (the actor's parameters are the trainer's ``actor`` state)."""
        return {
            "critics": self.critic_loss.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict, strict: bool = True, assign: bool = False):  # type: ignore[override]
        self.critic_loss.load_state_dict(state["critics"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])


def _finite(losses: dict[str, torch.Tensor], problems: torch.Size) -> torch.Tensor:
    """``[*P]``: every per-problem loss of ``losses`` is finite."""
    out = torch.ones(problems, dtype=torch.bool)
    for value in losses.values():
        out &= torch.isfinite(value.detach())
    return out


def _params_finite(params: Iterable[torch.Tensor], problem_dims: int) -> torch.Tensor:
    """``[*P]``: every parameter entry of the problem is finite."""
    out = None
    for p in params:
        ok = torch.isfinite(p.detach()).flatten(problem_dims).all(-1) if p.ndim > problem_dims else torch.isfinite(p)
        out = ok if out is None else out & ok
    return torch.ones((), dtype=torch.bool) if out is None else out


def _per_entry(value: object, param: torch.Tensor) -> bool:
    return torch.is_tensor(value) and value.shape == param.shape


def masked_step(optimizer: torch.optim.Optimizer, active: torch.Tensor) -> None:
    """``optimizer.step()`` for the ``active [*P]`` problems only: :class:`~torchrl_cmdp.optim.ProblemAdam` masks
    natively (one step count per problem); any other optimiser steps inside :func:`frozen`, which puts the inactive
    problems' parameters and per-entry state back as they were. With no active problem nothing steps."""
    if not active.any():
        return
    if isinstance(optimizer, ProblemAdam):
        optimizer.step(active=active)
        return
    with frozen(optimizer, ~active):
        optimizer.step()


@contextlib.contextmanager
def frozen(optimizer: torch.optim.Optimizer, inactive: torch.Tensor):
    """Inside, the optimiser may step every problem; on exit the ``inactive [*P]`` problems' parameters and their
    optimiser state (every state tensor shaped like its parameter) are restored bit for bit. A state scalar
    shared by all problems (a step count) is not per problem: use :class:`~torchrl_cmdp.optim.ProblemAdam` where
    that matters."""
    if not inactive.any():
        yield
        return
    params = [p for group in optimizer.param_groups for p in group["params"]]
    n = inactive.ndim
    saved = []
    for p in params:
        state = {k: v.clone() for k, v in optimizer.state.get(p, {}).items() if _per_entry(v, p)}
        saved.append((p, p.detach().clone(), state))
    yield
    with torch.no_grad():
        for p, value, state in saved:
            mask = inactive.reshape(*inactive.shape, *([1] * (p.ndim - n)))
            p.copy_(torch.where(mask, value, p))
            current = optimizer.state.get(p, {})
            for key, old in state.items():
                current[key] = torch.where(mask, old, current[key])


def clip_grad_norm_per_problem(params: Sequence[torch.Tensor], max_norm: float, problem_dims: int) -> None:
    """Clip the gradient of each problem (the leading ``problem_dims`` dims of every parameter) to ``max_norm``.

    With ``problem_dims = 0`` this is ``torch.nn.utils.clip_grad_norm_``; with stacked per-seed parameters the
    seeds' norms are computed and clipped separately, so one seed's gradient never scales another's.
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    if problem_dims == 0:
        torch.nn.utils.clip_grad_norm_([p for p in params if p.grad is not None], max_norm)
        return
    squares = sum(g.pow(2).flatten(problem_dims).sum(-1) for g in grads)
    scale = (max_norm / (squares.sqrt() + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.reshape(*scale.shape, *([1] * (g.ndim - problem_dims))))
