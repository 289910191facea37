"""Neural-network policies under constraints: sMDPO, GDA, CBP, sMDPO-COCOB, PPO-Lagrangian, CPPO-PID, CRPO and CPO
(docs/neural.md, docs/algorithms.md).

python recipes/safe_control.py                                  # sMDPO on CartPole with two costs, 5 seeds
python recipes/safe_control.py algorithm=gda                    # natural gradient; algorithm=cbp: coin betting
python recipes/safe_control.py env=gym env.id=Hopper-v4 env.cost=velocity seeds=[1]    # any gymnasium env
python recipes/safe_control.py env._target_=my_module.make_env  # a maker of one's own (docs/neural.md)
python recipes/safe_control.py algorithm=ppo_lag iterations=60 logger=tensorboard
python recipes/safe_control.py -m algorithm=smdpo,smdpo_cocob,ppo_lag,ppo_pid
python recipes/safe_control.py -m +search=smdpo                 # Optuna's search (docs/neural.md §search)
python recipes/safe_control.py checkpoint_every=10 hydra.run.dir=runs/a   # then resume=true to continue a kill

Reads top to bottom: :func:`build` makes the env with its constraint transform, the actor and the critics, GAE and
the episode estimator, the algorithm's parts (a registry entry: the primal loss and its optimiser, the multiplier
with its dual rule) and TorchRL's collector; :func:`train` is the loop — collect, estimate, the dual step, then the
primal step written out: ``A_L``, epochs of ``loss(minibatch)``, backward and step per seed; :func:`main` runs it.
"""

from __future__ import annotations

import functools
import math
import time
from pathlib import Path

import hydra
import torch
from hydra.utils import get_method
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from reproduction.launchers import exit_if_launcher_unavailable
from reproduction.neural_runs import RunRecords, run_in
from reproduction.runs import ConfigError, preflight, run_job
from reproduction.schemas import SAFE_CONTROL, SAFE_CONTROL_REQUIRED
from torchrl_cmdp.algorithms import check_hyperparameters, get_algorithm
from torchrl_cmdp.algorithms.neural import make_optimizer
from torchrl_cmdp.conf.checks import check_settings
from torchrl_cmdp.deploy.env import RECIPE_ENV_KEYS
from torchrl_cmdp.envs.safe import constraints_of, make_safe_env
from torchrl_cmdp.estimators.advantages import ConstrainedGAE
from torchrl_cmdp.estimators.on_policy import GAEEpisodeEstimator
from torchrl_cmdp.modules.networks import make_actor, make_critic
from torchrl_cmdp.modules.sampling import PerProblemSampler
from torchrl_cmdp.objectives.critics import ConstrainedCriticLoss
from torchrl_cmdp.trainers.collectors import make_collector
from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDual
from torchrl_cmdp.utils import check_count, check_number, check_seeds


def build(cfg: DictConfig) -> tuple[OnPolicyPrimalDual, str]:
    """The run's parts, every value checked where it is read, and the dual step's timing (``"next"``: before the
    primal step, OmniSafe's; ``"current"``: after)."""
    algo, env_cfg = cfg.algorithm, cfg.env
    seeds = check_seeds(cfg.seeds)
    device = torch.device(cfg.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={cfg.device} but CUDA is not available on this machine (use device=cpu).")

    # env: [seeds, envs] if torch-native (the networks stacked to match); env._target_ a user's maker, else env.maker
    settings = {k: v for k, v in env_cfg.items() if k not in RECIPE_ENV_KEYS}
    maker = get_method(env_cfg._target_) if env_cfg._target_ else functools.partial(make_safe_env, env_cfg.maker)
    workers = check_count(cfg.collector.workers, "collector.workers")
    if check_count(env_cfg.envs_per_seed, "env.envs_per_seed") % workers:
        raise ValueError(f"collector.workers ({workers}) must divide env.envs_per_seed ({env_cfg.envs_per_seed}).")
    steps_per_env = check_count(env_cfg.steps_per_env, "env.steps_per_env")
    env = maker(problems=len(seeds), device=device, **settings)
    batched = env.batch_dims == 2  # [seeds, envs] (ours); a user's maker may return [envs] for one seed
    if not batched:
        torch.manual_seed(seeds[0])  # plain networks draw their initial parameters from torch's generator
    constraints = constraints_of(env)
    obs_dim = env.observation_spec["observation"].shape[-1]
    net = {
        "num_cells": list(cfg.network.num_cells),
        "activation": cfg.network.activation,
        "seeds": seeds if batched else None,
    }

    # actor and critics (one reward critic, one K-headed cost critic); the estimator: episode statistics, the
    # windowed episode cost of the dual step and GAE advantages
    problems = (len(seeds),) if batched else ()
    actor = make_actor(
        obs_dim, env.action_spec, distribution=cfg.network.distribution, init_std=cfg.network.init_std, **net
    ).to(device)
    policy = PerProblemSampler(actor, len(seeds) if batched else None)  # each seed's actions from its own stream
    critic = make_critic(obs_dim, 1, "state_value", stream=1, **net).to(device)
    cost_critic = make_critic(obs_dim, len(constraints), "cost_value", stream=2, **net).to(device)
    gae = ConstrainedGAE(critic, cost_critic, gamma=cfg.gae.gamma, lmbda=cfg.gae.lmbda)
    estimator = GAEEpisodeEstimator(gae, problems, len(constraints), cfg.cost_window).to(device)

    # the algorithm (a registry entry, its defaults its preset): the primal loss and its step, the critics' loss and
    # Adam, the multipliers with their dual rule
    hyperparameters = check_hyperparameters(algo.name, {k: v for k, v in algo.items() if k != "name"}, "neural")
    critic_loss = ConstrainedCriticLoss(critic, cost_critic, reduction="none", functional=False)
    critic_lr = {"lr": check_number(cfg.critic.lr, "critic.lr", low=0.0, low_inclusive=False)}
    critic_optimizer = make_optimizer("adam", critic_loss.parameters(), critic_lr, len(problems))
    parts = get_algorithm(algo.name).neural(
        actor,
        critic_loss,
        critic_optimizer,
        constraints,
        problems,
        env_cfg.envs_per_seed * steps_per_env,
        device,
        **hyperparameters,
    )

    # collection: TorchRL's collector of the per-seed sampler, one batch of envs × steps per iteration (envs reset);
    # collector.kind=multi|ray runs the envs in worker processes, each with envs_per_seed / workers of them
    worker_env = functools.partial(
        maker, problems=len(seeds), device="cpu", **{**settings, "envs_per_seed": env_cfg.envs_per_seed // workers}
    )
    collector = make_collector(
        cfg.collector.kind,
        env if cfg.collector.kind == "single" else worker_env,
        policy,
        frames_per_batch=env.batch_size.numel() * steps_per_env,
        workers=workers,
        env_dim=len(problems),
        device=device,
        ray_address=cfg.collector.ray_address,
    )
    run = OnPolicyPrimalDual(
        env, collector, policy, estimator, parts.multiplier, parts.primal_update, seeds=seeds, reseed=True,
        device=device,
    )  # fmt: skip
    return run, parts.multiplier_timing


def train(run: OnPolicyPrimalDual, timing: str, iterations: int, records: RunRecords, progress: bool = False) -> None:
    """The loop, every seed at once, from the checkpoint's iteration (docs/algorithms.md §protocol); ``records``
    writes each iteration's row, evaluation (every ``eval_every``), checkpoint and ``policy.pt``."""
    start = records.resume(run)
    for t in tqdm(range(start, iterations), desc="safe_control", disable=not progress):
        tic, cpu = time.perf_counter(), time.process_time()
        run.seed_iteration(t)  # every draw of iteration t from (seed, t): actions, minibatches, resets
        data = run.collect()  # [seeds, envs, steps] of π_t
        estimates = run.estimate(t, data)  # episode returns and costs, Ĉ, GAE advantages of reward and costs
        cost_hat, lam = run.cost_estimate(estimates), run.multiplier.value.clone()
        if timing == "next":
            run.dual_step(cost_hat)  # λ_{t+1} from Ĉ, before the primal step (OmniSafe's order)
        # the primal step: A_L with λ, then epochs of the loss over per-seed minibatches (docs/neural.md §trainer),
        # in one stage (CUP: two, its reward step and its projection)
        diagnostics, diverged = {}, torch.zeros_like(run.alive)
        for update in run.primal_update.stages:
            state = update.begin(data, estimates, run.multiplier.value, dead=~run.alive | diverged)
            if update.trust_region is not None:  # GDA, CRPO, CPO: one trust-region step on the whole batch
                state.diagnostics = update.trust_region.step(state.batch, estimates, state.steps, state.masks.healthy)
            for _ in state.epochs():  # a seed stops on its own KL (kl_check=epoch) or diverges on a non-finite loss
                for minibatch in state.minibatches():  # [seeds, minibatch_size], each seed in its own order
                    critic_loss = update.critic_loss(minibatch)  # per sample: loss_critic, loss_cost_critic
                    actor_loss = update.primal_loss(minibatch) if state.masks.actor.any() else None
                    actor, critic = state.per_seed(actor_loss, critic_loss)  # each seed's mean losses [seeds]
                    if actor is not None:  # Σ_seeds backward, each seed's gradient clipped, the active seeds step
                        update.actor_step.step(actor, state.masks.actor)
                    if critic is not None:
                        update.critic_step.step(critic, state.masks.critic)
            result = state.finish()  # a seed that diverged in the stage gets its networks of before it back
            diverged = diverged | result.pop("diverged")
            diagnostics.update(result)
        diagnostics = run.primal_done(t, {**diagnostics, "diverged": diverged})  # a diverged seed: isolated
        if timing == "current":
            run.dual_step(cost_hat)
        records.end_iteration(t, run, estimates, lam, diagnostics, tic, cpu)  # the row, evaluation, checkpoint


def main(cfg: DictConfig, run_dir: Path) -> float:
    """Train in the run directory: ``metrics.csv`` (a row per seed and iteration, flushed as each ends),
    ``eval.csv`` and ``best_policy.pt`` (the evaluations during training), ``policy.pt`` and ``complete.json``;
    return the run's ``search_score`` (what a search maximises). The directory is claimed first
    (docs/conventions.md §run directories): a directory of another fingerprint is refused, naming the keys that
    differ, and one another process holds too. With ``resume=true`` a finished run of this fingerprint is not
    trained again (its recorded score is returned) and an unfinished one continues from its checkpoint.
    """
    check_settings(cfg, SAFE_CONTROL, required=SAFE_CONTROL_REQUIRED)  # every setting's range, before any work
    check_hyperparameters(cfg.algorithm.name, {k: v for k, v in cfg.algorithm.items() if k != "name"}, "neural")
    return run_in(cfg, run_dir, build, train)


def experiment(cfg: dict, run_dir: Path) -> float:
    try:
        return main(OmegaConf.create(cfg), run_dir)
    except ValueError as error:  # a bad value: one line naming the parameter, no traceback
        raise ConfigError(str(error)) from error


@hydra.main(config_path="config/safe_control", config_name="safe_control", version_base=None)
def app(cfg: DictConfig) -> float:
    """The score: what hydra/sweeper=optuna maximises; a job that failed in a sweep (its error in its
    ``job_error.txt``, named at the sweep's end) scores ``-inf``, so a search goes on past it."""
    value = run_job("safe_control", experiment, cfg)
    return -math.inf if value is None else value


if __name__ == "__main__":
    exit_if_launcher_unavailable("safe_control")
    preflight("safe_control")
    app()
