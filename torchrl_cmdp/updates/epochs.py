"""The primal update of a neural policy: epochs of a TorchRL loss over minibatches (docs/neural.md §trainer)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.objectives import LossModule

from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.objectives.common import total_loss
from torchrl_cmdp.objectives.critics import ConstrainedCriticLoss
from torchrl_cmdp.optim.cpo import CPOStep
from torchrl_cmdp.optim.natural_gradient import NaturalGradient
from torchrl_cmdp.utils import TrainingDivergedError, as_hyperparameter, check_count


class LossEpochs(nn.Module):
    """``A_L`` by ``lagrangian`` with the multipliers it is given, then ``epochs`` passes over minibatches
    (TorchRL replay buffer, ``SamplerWithoutReplacement``) of ``primal_loss`` (``SMDPOLoss``, ``ClipPPOLoss``, …)
    and ``critic_loss``, each with its optimiser, per-problem gradient clipping and an optional KL early stop.

    A :class:`~torchrl_cmdp.updates.base.SampledPrimalUpdate` of the on-policy trainer. Every minibatch keeps
    every problem (``[*P, mb]``); a step on ``loss × n_problems`` gives each problem's parameters the gradient of
    its own mean loss. A non-finite loss or actor parameter raises :class:`TrainingDivergedError` (the batch of
    neural problems stops; docs/conventions.md §divergence).

    Args:
        actor: the policy (its parameters are checked after each epoch).
        primal_loss: a TorchRL loss reading the Lagrangian advantage (``lagrangian``'s output key).
        critic_loss: the critics' regression loss.
        lagrangian: the advantage mixer.
        actor_optimizer, critic_optimizer: optimisers over the actor's and the critics' parameters.
        samples_per_problem: ``N·T``, samples of each problem per iteration.
        epochs: passes over the batch per iteration (sMDPO's ``m``).
        minibatch_size: samples per problem in a minibatch; must divide ``samples_per_problem``.
        problem_dims: the number of leading problem dims (``len(P)``).
        max_grad_norm: per-problem gradient clipping (``inf``: none).
        target_kl: stop once an epoch's mean ``kl_approx`` exceeds it (``None``: never).
        kl_check: ``"epoch"`` (the check above, after each epoch; OmniSafe's) or ``"minibatch"`` (before each
            actor step: the actor stops as soon as a minibatch's ``kl_approx`` from ``π_t`` exceeds ``target_kl``,
            the critics finish their epochs; for steps with no learning rate to bound them, e.g. coin betting).
        A :class:`~torchrl_cmdp.optim.NaturalGradient` actor optimiser takes one trust-region step on the whole
        batch instead (its loss's per-problem ``surrogate`` and ``kl``); the epochs then train the critics.
        device: where the replay buffer lives.
    """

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
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        self.actor, self.primal_loss, self.critic_loss, self.lagrangian = actor, primal_loss, critic_loss, lagrangian
        self.actor_optimizer, self.critic_optimizer = actor_optimizer, critic_optimizer
        self.epochs = check_count(epochs, "epochs")
        self.minibatch_size = check_count(minibatch_size, "minibatch_size")
        samples_per_problem = check_count(samples_per_problem, "samples_per_problem")
        if samples_per_problem % self.minibatch_size:
            raise ValueError(
                f"minibatch_size ({self.minibatch_size}) must divide the samples per problem and iteration "
                f"(envs × steps_per_env = {samples_per_problem})."
            )
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)
        self.max_grad_norm = float(as_hyperparameter(max_grad_norm, "max_grad_norm", high_inclusive=True))
        self.target_kl = None if target_kl is None else float(as_hyperparameter(target_kl, "target_kl"))
        if kl_check not in ("epoch", "minibatch"):
            raise ValueError(f"kl_check must be 'epoch' or 'minibatch', got {kl_check!r}.")
        self.kl_check = kl_check
        self.cost_estimate_key = cost_estimate_key
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(samples_per_problem, device=torch.device(device)),
            sampler=SamplerWithoutReplacement(drop_last=True),
            batch_size=self.minibatch_size,
        )

    def forward(
        self, data: TensorDictBase, estimates: TensorDictBase, multiplier: torch.Tensor, dead: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Mix the advantages of ``data`` with ``multiplier``, then run the epochs; returns the mean of every
        ``loss_*`` and ``kl_approx`` over the minibatches, and ``epochs_run``."""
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
        n = self.problem_dims
        flat = data.reshape(*problems, -1)
        samples_first = flat.permute(n, *range(n)) if n else flat  # [M, *P]: minibatches keep every problem
        self.buffer.empty()
        self.buffer.extend(samples_first)
        sums: dict[str, float] = {}
        diagnostics: dict[str, torch.Tensor] = {}
        trust_region = isinstance(self.actor_optimizer, NaturalGradient)
        if trust_region:  # one natural-gradient (or CPO) step on the whole batch; the epochs train the critics only
            diagnostics = self._trust_region_step(flat, estimates, horizon=data.shape[-1])
        count, epochs_run, actor_stopped = 0, 0, False
        for _ in range(self.epochs):
            epoch_kl, epoch_batches = 0.0, 0
            for minibatch in self.buffer:
                minibatch = minibatch.permute(*range(1, n + 1), 0) if n else minibatch  # [*P, mb]
                critic_out = self.critic_loss(minibatch)
                actor_out = TensorDict() if trust_region or actor_stopped else self.primal_loss(minibatch)
                if self.kl_check == "minibatch" and self._beyond_target(float(actor_out.get("kl_approx", 0.0))):
                    actor_stopped, actor_out = True, TensorDict()  # π has left the region around π_t: critics only
                if actor_out.keys():
                    self._optimise(self.actor_optimizer, total_loss(actor_out), problems)
                self._optimise(self.critic_optimizer, total_loss(critic_out), problems)
                for key, value in (*actor_out.items(), *critic_out.items()):
                    if key.startswith("loss_") or key == "kl_approx":
                        sums[key] = sums.get(key, 0.0) + float(value.detach().sum())
                count += 1
                epoch_kl += float(actor_out.get("kl_approx", torch.zeros(())).detach().mean())
                epoch_batches += 1
                if not all(math.isfinite(v) for v in sums.values()):
                    raise TrainingDivergedError(f"a non-finite loss: {sums}.")
            epochs_run += 1
            bad = [name for name, p in self.actor.named_parameters() if not torch.isfinite(p).all()]
            if bad:
                raise TrainingDivergedError(f"non-finite actor parameters {bad[:3]}.")
            if self.kl_check == "epoch" and self._beyond_target(epoch_kl / max(epoch_batches, 1)):
                break
        out = {key: torch.full(problems, value / max(count, 1), dtype=torch.float64) for key, value in sums.items()}
        out["epochs_run"] = torch.full(problems, epochs_run, dtype=torch.long)
        out.update(diagnostics)
        return out

    def _beyond_target(self, kl: float) -> bool:
        return self.target_kl is not None and kl > self.target_kl

    def _trust_region_step(
        self, batch: TensorDictBase, estimates: TensorDictBase, horizon: int
    ) -> dict[str, torch.Tensor]:
        """The natural-gradient step on the whole batch ``[*P, M]`` (GDA, docs/algorithms.md §GDA): the loss's
        per-problem ``surrogate`` and its mean KL from the policy before the step. A :class:`CPOStep` also gets the
        linearised episode costs ``horizon · mean_i r_i (−σ_k) Ā_{c,k,i}`` (centred cost advantages; ``horizon``
        the steps per env of the batch) and the violations ``Ĉ − d`` of the estimates (docs/algorithms.md §CPO)."""
        loss, optimizer, k = self.primal_loss, self.actor_optimizer, self.actor_optimizer.fisher_subsample
        fisher_batch = batch[..., ::k] if k > 1 else batch  # every k-th sample of each problem for Fv
        with torch.no_grad():
            reference, fisher_reference = loss.distribution(batch), loss.distribution(fisher_batch)
        closures = (
            lambda: -loss(batch)["surrogate"],
            lambda: loss.kl(batch, reference),
        )
        fisher = lambda: loss.kl(fisher_batch, fisher_reference)  # noqa: E731
        if isinstance(optimizer, CPOStep):
            constraints = self.lagrangian.constraints
            n = self.problem_dims
            cost_adv = batch.get(self.lagrangian.tensor_keys.cost_advantage)
            cost_adv = cost_adv - cost_adv.mean(tuple(range(n, cost_adv.ndim - 1)), keepdim=True)
            cost_like = cost_adv * -constraints.signs(cost_adv)  # a utility's advantage counts against it
            violation = constraints.violation(estimates.get(self.cost_estimate_key).to(cost_adv))
            result = optimizer.step(
                *closures, lambda: horizon * loss.ratio_weighted_mean(batch, cost_like), violation, fisher
            )
        else:
            result = optimizer.step(*closures, fisher)
        if not all(torch.isfinite(p).all() for p in self.actor.parameters()):
            raise TrainingDivergedError("non-finite actor parameters after the natural-gradient step.")
        out = {
            "kl_approx": result["kl"].double(),
            "step_fraction": result["step_fraction"].double(),
            "step_accepted": result["accepted"].long(),
        }
        if "recovery" in result:
            out["recovery_step"] = result["recovery"].long()
        return out

    def _optimise(self, optimizer: torch.optim.Optimizer, loss: torch.Tensor, problems: torch.Size) -> None:
        """A step on ``loss × n_problems``: every problem's parameters get the gradient of its own mean loss."""
        optimizer.zero_grad(set_to_none=True)
        (loss * max(math.prod(problems), 1)).backward()
        if math.isfinite(self.max_grad_norm):
            clip_grad_norm_per_problem(
                [p for group in optimizer.param_groups for p in group["params"]], self.max_grad_norm, len(problems)
            )
        optimizer.step()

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
