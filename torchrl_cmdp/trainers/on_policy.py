"""The sampled, on-policy primal-dual trainer for neural policies (docs/neural.md §trainer).

One iteration, for every problem (seed) of the batch at once:

1. collect ``T`` steps of every env with ``π_t`` (a TorchRL ``Collector``, envs reset at each iteration);
2. estimate: Monte-Carlo episode statistics, the dual step's episode cost ``Ĉ``, and GAE advantages and
   value targets for the reward and the ``K`` costs;
3. dual step ``λ ← rule(λ, Ĉ)`` (with ``multiplier_timing="next"`` the primal step uses the new ``λ``,
   OmniSafe's order; ``"current"`` uses ``λ_t``, the tabular trainer's default);
4. ``LagrangianAdvantage`` mixes the advantages with ``λ``;
5. primal: ``epochs`` passes over minibatches (TorchRL replay buffer, ``SamplerWithoutReplacement``) of the
   primal loss (``SMDPOLoss``, ``ClipPPOLoss``, ...) and the critics' loss, each with its optimiser, per-problem
   gradient clipping and an optional KL early stop.

Every random draw of iteration ``t`` comes from generators seeded by ``(seeds, t)``, so the state of a run at
an iteration boundary is its modules' ``state_dict``s: :meth:`state_dict` / :meth:`load_state_dict` resume it
exactly.
"""

from __future__ import annotations

import importlib.util
import math
import time
from collections.abc import Callable, Sequence
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.collectors import BaseCollector, Collector, MultiSyncCollector
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.objectives import LossModule

from torchrl_cmdp.estimators.advantages import ConstrainedGAE
from torchrl_cmdp.estimators.episodes import EpisodeCostWindow, MonteCarloReturns
from torchrl_cmdp.launchers import unreachable_ray_address
from torchrl_cmdp.modules.lagrangian import LagrangianAdvantage
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier
from torchrl_cmdp.objectives.common import total_loss
from torchrl_cmdp.objectives.critics import ConstrainedCriticLoss
from torchrl_cmdp.trainers.primal_dual import TrainingDivergedError
from torchrl_cmdp.transforms.normalization import RunningObservationNorm
from torchrl_cmdp.utils import as_hyperparameter, check_count

MultiplierTiming = Literal["current", "next"]
CollectorKind = Literal["single", "multi", "ray"]


class OnPolicyPrimalDualTrainer(nn.Module):
    """Estimate → dual step → Lagrangian advantage → primal epochs, on a batch ``P`` of problems.

    Args:
        env: the constrained env, batch ``[*P, N]`` (torch-native, one row of ``N`` envs per problem) or ``[N]``
            (``P = ()``, e.g. a gymnasium vector env).
        actor: the stochastic policy (writes ``action`` and ``action_log_prob``).
        primal_loss: a TorchRL loss on the actor reading the mixed advantage (``SMDPOLoss``, ``ClipPPOLoss``).
        critic_loss: the critics' regression loss.
        gae: the reward/cost advantage estimator (holds the same critics).
        multiplier: ``λ[*P, K]`` and its dual rule.
        lagrangian: the advantage mixer; its output key is what ``primal_loss`` reads as ``advantage``.
        actor_optimizer, critic_optimizer: optimisers over the actor's and the critics' parameters.
        steps_per_env: ``T``, steps of each env per iteration.
        epochs: passes over the batch per iteration (sMDPO's ``m``).
        minibatch_size: samples per problem in a minibatch; must divide ``N·T``.
        max_grad_norm: per-problem gradient clipping (``inf``: none).
        target_kl: stop the epochs of an iteration once the mean ``kl_approx`` of an epoch exceeds it (``None``:
            never).
        gamma: discount of the reported ``discounted_return`` (the critics' is ``gae.gamma``).
        seeds: the problems' run numbers (they seed every random stream).
        cost_window: batches of the running episode-cost window.
        device: where the networks, losses, advantages and the replay buffer live.
        collector: ``"single"`` (TorchRL's ``Collector`` in this process, on ``env``), ``"multi"``
            (``MultiSyncCollector``: ``workers`` processes) or ``"ray"`` (``RayCollector``: ``workers`` Ray actors,
            on the cluster at ``ray_address`` or a local one); see :func:`make_collector`.
        env_maker: for ``multi``/``ray``, a picklable factory of one worker's env (``N / workers`` envs per problem).
    """

    def __init__(
        self,
        env: EnvBase,
        actor: TensorDictModuleBase,
        primal_loss: LossModule,
        critic_loss: ConstrainedCriticLoss,
        gae: ConstrainedGAE,
        multiplier: LagrangeMultiplier,
        lagrangian: LagrangianAdvantage,
        actor_optimizer: torch.optim.Optimizer,
        critic_optimizer: torch.optim.Optimizer,
        *,
        steps_per_env: int,
        epochs: int,
        minibatch_size: int,
        seeds: Sequence[int],
        max_grad_norm: float = math.inf,
        target_kl: float | None = None,
        gamma: float = 0.99,
        multiplier_timing: MultiplierTiming = "next",
        cost_window: int = 10,
        device: torch.device | str = "cpu",
        collector: CollectorKind = "single",
        env_maker: Callable[[], EnvBase] | None = None,
        workers: int = 1,
        ray_address: str | None = None,
    ) -> None:
        super().__init__()
        if multiplier_timing not in ("current", "next"):
            raise ValueError(f"multiplier_timing must be 'current' or 'next', got {multiplier_timing!r}.")
        self.env, self.actor = env, actor
        self.primal_loss, self.critic_loss, self.gae = primal_loss, critic_loss, gae
        self.multiplier, self.lagrangian = multiplier, lagrangian
        self.actor_optimizer, self.critic_optimizer = actor_optimizer, critic_optimizer
        self.seeds = [int(s) for s in seeds]
        self.problem_shape = tuple(multiplier.value.shape[:-1])
        n_problem_dims = len(self.problem_shape)
        if tuple(env.batch_size[:n_problem_dims]) != self.problem_shape or env.batch_size.numel() == 0:
            raise ValueError(
                f"env batch {tuple(env.batch_size)} must start with the multiplier's problems {self.problem_shape}."
            )
        _check_action_spec(actor, env)
        self.steps_per_env = check_count(steps_per_env, "steps_per_env")
        self.epochs = check_count(epochs, "epochs")
        self.minibatch_size = check_count(minibatch_size, "minibatch_size")
        self.samples_per_problem = env.batch_size[n_problem_dims:].numel() * self.steps_per_env
        if self.samples_per_problem % self.minibatch_size:
            raise ValueError(
                f"minibatch_size ({self.minibatch_size}) must divide the samples per problem and iteration "
                f"(envs × steps_per_env = {self.samples_per_problem})."
            )
        self.max_grad_norm = float(as_hyperparameter(max_grad_norm, "max_grad_norm", high_inclusive=True))
        self.target_kl = None if target_kl is None else float(as_hyperparameter(target_kl, "target_kl"))
        self.multiplier_timing = multiplier_timing
        self.device = torch.device(device)
        self.returns = MonteCarloReturns(gamma, problem_dims=n_problem_dims)
        self.cost_estimate = EpisodeCostWindow(self.problem_shape, len(multiplier.constraints), cost_window).to(
            self.device
        )
        if collector != "single" and any(isinstance(t, RunningObservationNorm) for t in getattr(env, "transform", [])):
            raise ValueError(
                f"collector.kind={collector} needs env.normalize_observations=false: the statistics would live in "
                "the worker processes."
            )
        self.collector_kind = collector
        self.collector = make_collector(
            collector,
            env if collector == "single" else env_maker,
            actor,
            frames_per_batch=env.batch_size.numel() * self.steps_per_env,
            workers=workers,
            env_dim=n_problem_dims,
            device=self.device,
            ray_address=ray_address,
        )
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(self.samples_per_problem, device=self.device),
            sampler=SamplerWithoutReplacement(drop_last=True),
            batch_size=self.minibatch_size,
        )
        self.frames = 0

    # ------------------------------------------------------------------------------------------------ streams
    def seed_iteration(self, iteration: int) -> None:
        """Seed torch's generator (actions, minibatches) and the env for ``iteration`` from ``(seeds, iteration)``."""
        seed = hash((*self.seeds, int(iteration))) % (2**31 - 1)
        torch.manual_seed(seed)
        self.collector.set_seed(seed)

    # ------------------------------------------------------------------------------------------------ one step
    def step(self, iteration: int) -> TensorDict:
        """Run iteration ``iteration``; returns its metrics, a TensorDict of batch ``P`` (one entry per problem)."""
        start = time.perf_counter()
        self.seed_iteration(iteration)
        data = self.collect()
        self.frames += data.numel() // max(math.prod(self.problem_shape), 1)  # per problem
        for transform in getattr(self.env, "transform", []):
            if isinstance(transform, RunningObservationNorm):
                transform.update_(data.get("observation"))  # for the next batch; this one keeps its statistics
        statistics = self.returns(data)
        cost_hat = self.cost_estimate(statistics)
        self.gae(data)
        lam_t = self.multiplier.value.clone()
        if self.multiplier_timing == "current":
            self.lagrangian(data)
            self.multiplier.step(cost_hat)
        else:
            self.multiplier.step(cost_hat)
            self.lagrangian(data)
        losses = self._primal_epochs(data, iteration)
        entropy = -data.get("action_log_prob").reshape(*self.problem_shape, -1).mean(-1)
        constraints = self.multiplier.constraints
        return TensorDict(
            frames=torch.full(self.problem_shape, self.frames, dtype=torch.long),
            discounted_return=statistics["discounted_return"],
            episode_return=statistics["episode_return"],
            episode_cost=statistics["episode_cost"],
            episode_length=statistics["episode_length"],
            episodes=statistics["episodes"],
            cost_estimate=cost_hat,
            violation=constraints.violation(cost_hat),
            multiplier=lam_t,
            entropy=entropy.detach().to(torch.float64),
            seconds=torch.full(self.problem_shape, time.perf_counter() - start, dtype=torch.float64),
            **losses,
            batch_size=self.problem_shape,
        )

    def collect(self) -> TensorDictBase:
        """One batch of ``π_t``: ``[*P, N, T]`` on the trainer's device, whatever the collector kind."""
        data = self.collector.next()
        if self.collector_kind == "ray":  # the workers' batches stacked first: [w, *P, N/w, T] → [*P, N, T]
            n = len(self.problem_shape)
            data = data.permute(*range(1, n + 1), 0, *range(n + 1, data.batch_dims)) if n else data
            data = data.reshape(*self.problem_shape, -1, data.shape[-1])
        return data.to(self.device)

    def _primal_epochs(self, data: TensorDictBase, iteration: int) -> dict[str, torch.Tensor]:
        n = len(self.problem_shape)
        flat = data.reshape(*self.problem_shape, -1)
        samples_first = flat.permute(n, *range(n)) if n else flat  # [M, *P]: minibatches keep every problem
        self.buffer.empty()
        self.buffer.extend(samples_first)
        sums: dict[str, float] = {}
        count, epochs_run = 0, 0
        for _ in range(self.epochs):
            epoch_kl, epoch_batches = 0.0, 0
            for minibatch in self.buffer:
                minibatch = minibatch.permute(*range(1, n + 1), 0) if n else minibatch  # [*P, mb]
                actor_out = self.primal_loss(minibatch)
                critic_out = self.critic_loss(minibatch)
                self._optimise(self.actor_optimizer, total_loss(actor_out))
                self._optimise(self.critic_optimizer, total_loss(critic_out))
                for key, value in (*actor_out.items(), *critic_out.items()):
                    if key.startswith("loss_") or key == "kl_approx":
                        sums[key] = sums.get(key, 0.0) + float(value.detach().sum())
                count += 1
                epoch_kl += float(actor_out.get("kl_approx", torch.zeros(())).detach().mean())
                epoch_batches += 1
                if not all(math.isfinite(v) for v in sums.values()):
                    raise TrainingDivergedError(f"a non-finite loss at iteration {iteration}: {sums}.", TensorDict())
            epochs_run += 1
            bad = [n for n, p in self.actor.named_parameters() if not torch.isfinite(p).all()]
            if bad:
                raise TrainingDivergedError(
                    f"non-finite actor parameters {bad[:3]} at iteration {iteration}.", TensorDict()
                )
            if self.target_kl is not None and epoch_kl / max(epoch_batches, 1) > self.target_kl:
                break
        self.collector.update_policy_weights_()
        out = {key: torch.full(self.problem_shape, value / count, dtype=torch.float64) for key, value in sums.items()}
        out["epochs_run"] = torch.full(self.problem_shape, epochs_run, dtype=torch.long)
        return out

    def _optimise(self, optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        """A step on ``loss × n_problems``: every problem's parameters get the gradient of its own mean loss."""
        optimizer.zero_grad(set_to_none=True)
        n_problems = max(math.prod(self.problem_shape), 1)
        (loss * n_problems).backward()
        if math.isfinite(self.max_grad_norm):
            clip_grad_norm_per_problem(
                [p for group in optimizer.param_groups for p in group["params"]],
                self.max_grad_norm,
                len(self.problem_shape),
            )
        optimizer.step()

    # ------------------------------------------------------------------------------------------------ state
    def state_dict(self, *args, **kwargs) -> dict:  # type: ignore[override]
        """Everything a resumed run needs: networks, optimisers, multiplier (with its rule's state), the cost
        window, the env's transforms (e.g. observation-normalisation statistics) and the frame count."""
        return {
            "actor": self.actor.state_dict(),
            "critics": self.critic_loss.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "multiplier": self.multiplier.state_dict(),
            "cost_estimate": self.cost_estimate.state_dict(),
            "env": self.env.state_dict(),
            "frames": self.frames,
        }

    def load_state_dict(self, state: dict, strict: bool = True, assign: bool = False):  # type: ignore[override]
        self.actor.load_state_dict(state["actor"])
        self.critic_loss.load_state_dict(state["critics"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.multiplier.load_state_dict(state["multiplier"])
        self.cost_estimate.load_state_dict(state["cost_estimate"])
        self.env.load_state_dict(state["env"])
        self.frames = int(state["frames"])
        self.collector.update_policy_weights_()

    def shutdown(self) -> None:
        self.collector.shutdown()


def make_collector(
    kind: CollectorKind,
    env: EnvBase | Callable[[], EnvBase],
    actor: TensorDictModuleBase,
    *,
    frames_per_batch: int,
    workers: int = 1,
    env_dim: int = 0,
    device: torch.device | str = "cpu",
    ray_address: str | None = None,
) -> BaseCollector:
    """TorchRL's collector of ``kind`` for on-policy batches of ``frames_per_batch`` frames, envs reset at each
    batch; the policy's weights reach the workers through TorchRL's own weight updaters
    (``collector.update_policy_weights_()``).

    * ``single``: ``Collector`` on ``env`` (an env or a factory);
    * ``multi``: ``MultiSyncCollector`` over ``workers`` processes, each running ``env()`` (``N / workers`` envs
      per problem), batches concatenated along the env dim ``env_dim``;
    * ``ray``: ``RayCollector`` with ``workers`` remote collectors (``ray_address``: an existing cluster, else a
      local Ray instance); batches stacked by worker (the trainer folds them back).

    Seeds: the env streams are seeded through ``collector.set_seed``; in ``multi`` and ``ray`` the actions are
    sampled in the workers with their own generators, so those runs are not bit-reproducible (docs/scaling.md).
    """
    check_count(workers, "collector.workers")
    common = {"total_frames": -1, "reset_at_each_iter": True}
    if kind == "single":
        return Collector(
            env,
            actor,
            frames_per_batch=frames_per_batch,
            policy_device=device,
            storing_device=device,
            auto_register_policy_transforms=False,
            **common,
        )
    if not callable(env) or isinstance(env, EnvBase):
        raise ValueError(f"collector.kind={kind} needs an env factory (env_maker), not an env instance.")
    if frames_per_batch % workers:
        raise ValueError(f"collector.workers ({workers}) must divide the frames per batch ({frames_per_batch}).")
    if kind == "multi":
        return MultiSyncCollector(
            [env] * workers,
            actor,
            frames_per_batch=frames_per_batch,
            cat_results=env_dim,
            storing_device=device,
            auto_register_policy_transforms=False,
            **common,
        )
    if kind == "ray":
        try:
            from torchrl.collectors.distributed import RayCollector
            from torchrl.collectors.weight_update import RayWeightUpdater
        except ImportError as error:  # pragma: no cover - torchrl ships it; ray itself is the extra
            raise ValueError(f"collector.kind=ray needs the Ray extra: pip install -e '.[ray]' ({error})") from None
        if importlib.util.find_spec("ray") is None:
            raise ValueError("collector.kind=ray needs the Ray extra: pip install -e '.[ray]'.")
        problem = unreachable_ray_address(ray_address, "collector.ray_address") if ray_address else None
        if problem:
            raise ValueError(problem)
        # TorchRL's RayWeightUpdater ships the weights through Ray's object store: it works wherever Ray does (the
        # default RayWeightSyncScheme opens a torch.distributed group at the host name's address instead)
        updater = RayWeightUpdater(policy_weights=TensorDict.from_module(actor).data, remote_collectors=[])
        collector = RayCollector(
            [env] * workers,
            actor,
            frames_per_batch=frames_per_batch,  # RayCollector splits it between its collectors
            num_collectors=workers,
            sync=True,
            collector_class=Collector,
            collector_kwargs={"auto_register_policy_transforms": False},
            # no address: a local Ray instance on the loopback interface
            ray_init_config={"address": ray_address}
            if ray_address
            else {"num_cpus": workers, "_node_ip_address": "127.0.0.1"},
            remote_configs={"num_cpus": 1, "num_gpus": 0},
            total_frames=2**62,  # RayCollector does not read -1 as endless
            reset_at_each_iter=True,
            weight_updater=updater,
        )
        updater.remote_collectors = collector.remote_collectors
        updater._batches_since_weight_update = [0] * len(collector.remote_collectors)
        return collector
    raise ValueError(f"collector.kind must be 'single', 'multi' or 'ray', got {kind!r}.")


def _check_action_spec(actor: TensorDictModuleBase, env: EnvBase) -> None:
    """An actor built for another action space fails here, naming both specs, not deep inside the collector."""
    spec = getattr(actor, "spec", None)
    spec = spec.get("action", None) if spec is not None and hasattr(spec, "keys") else spec
    expected = env.action_spec
    if spec is None:
        return
    if (
        type(spec) is not type(expected)
        or spec.shape != expected.shape
        or getattr(spec, "space", None) != getattr(expected, "space", None)
    ):
        raise ValueError(
            f"the actor's action spec {type(spec).__name__}{tuple(spec.shape)} does not match the env's "
            f"action_spec {type(expected).__name__}{tuple(expected.shape)}."
        )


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
