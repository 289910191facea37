"""Off-policy constrained RL: SAC-Lagrangian from a replay buffer, every seed one batch (docs/off_policy.md).

python recipes/off_policy.py                                      # HalfCheetah velocity, 3 seeds, 1e6 steps each
python recipes/off_policy.py sac=sac_lag_cocob                    # COCOB on lambda (sac=sac_lag_pid: PID)
python recipes/off_policy.py env=walker2d_velocity algorithm.dual_signal=q_cost
python recipes/off_policy.py checkpoint_every=10 hydra.run.dir=runs/a   # then resume=true to continue a kill

Reads top to bottom like TorchRL's sota ``sac.py``: :func:`build` makes the env with its constraint transform, the
tanh-Gaussian actor and the twin critics of the reward and of the costs (stacked per seed), the loss, the replay
buffer, the optimisers, the multiplier with its dual rule and TorchRL's collector; :func:`train` is the loop —
collect, estimate, the batch into the buffer, then gradient steps on replayed minibatches with λ's dual steps
between them; the run directory, checkpoints, evaluation and ``policy.pt`` are ``safe_control``'s
(``reproduction.neural_runs``).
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
from torchrl.data import Bounded
from tqdm.auto import tqdm

from reproduction.launchers import exit_if_launcher_unavailable
from reproduction.neural_runs import RunRecords, run_in
from reproduction.runs import ConfigError, preflight, run_job
from reproduction.schemas import OFF_POLICY, OFF_POLICY_REQUIRED
from torchrl_cmdp.algorithms.neural import make_dual_rule, make_optimizer
from torchrl_cmdp.conf.checks import check_settings
from torchrl_cmdp.data import make_replay_buffer
from torchrl_cmdp.deploy.env import RECIPE_ENV_KEYS
from torchrl_cmdp.envs.safe import constraints_of, make_safe_env
from torchrl_cmdp.estimators import EpisodeEstimator
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier
from torchrl_cmdp.modules.networks import make_actor, make_qvalue
from torchrl_cmdp.modules.sampling import PerProblemSampler, UniformWarmup
from torchrl_cmdp.objectives.sac_lagrangian import SACLagrangianLoss
from torchrl_cmdp.optim.per_seed import PerSeedStep
from torchrl_cmdp.streams import ProblemNoise
from torchrl_cmdp.trainers.collectors import make_collector
from torchrl_cmdp.trainers.off_policy import OffPolicyPrimalDual, OffPolicySchedule, q_cost_scale
from torchrl_cmdp.updates.off_policy import ReplayUpdate, updates_per_batch
from torchrl_cmdp.utils import check_count, check_seeds


def build(cfg: DictConfig) -> tuple[OffPolicyPrimalDual, OffPolicySchedule]:
    """The run's parts, every value checked where it is read, and its schedule."""
    algo, env_cfg = cfg.algorithm, cfg.env
    seeds = check_seeds(cfg.seeds)
    device = torch.device(cfg.device)

    # env: [seeds, envs], one row of envs per seed (torch-native: the networks are stacked to match)
    settings = {k: v for k, v in env_cfg.items() if k not in RECIPE_ENV_KEYS}
    maker = get_method(env_cfg._target_) if env_cfg._target_ else functools.partial(make_safe_env, env_cfg.maker)
    steps_per_env = check_count(env_cfg.steps_per_env, "env.steps_per_env")
    env = maker(problems=len(seeds), device=device, **settings)
    if env.batch_dims != 2 or not isinstance(env.action_spec, Bounded):
        raise ValueError(
            f"off_policy needs an env of batch [seeds, envs] with continuous (Bounded) actions, got batch "
            f"{list(env.batch_size)} and a {type(env.action_spec).__name__} action spec."
        )
    constraints = constraints_of(env)
    obs_dim, act_dim = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    net = {"num_cells": list(cfg.network.num_cells), "activation": cfg.network.activation, "seeds": seeds}

    # the actor (tanh-Gaussian) drawing each seed's actions from its own stream, uniform during the warm-up; twin
    # critics of the reward and of the K costs
    actor = make_actor(
        obs_dim, env.action_spec, distribution=cfg.network.distribution, init_std=cfg.network.init_std, **net
    ).to(device)
    policy = UniformWarmup(PerProblemSampler(actor, len(seeds)), env.action_spec, len(seeds)).to(device)
    members = check_count(algo.critic_members, "algorithm.critic_members")
    qvalue = make_qvalue(obs_dim, act_dim, 1, "state_action_value", members=members, stream=1, **net).to(device)
    cost_qvalue = make_qvalue(
        obs_dim, act_dim, len(constraints), "cost_action_value", members=members, stream=2, **net
    ).to(device)

    # the loss, the replay buffer, one per-seed step per optimiser, the multiplier with its dual rule
    loss = SACLagrangianLoss(
        actor, qvalue, cost_qvalue, constraints, gamma=algo.gamma, cost_gamma=algo.cost_gamma, alpha=algo.alpha,
        auto_alpha=algo.auto_alpha, rescale=algo.rescale, noise=ProblemNoise(len(seeds)),
    ).to(device)  # fmt: skip
    names = ("algorithm.buffer_size", "algorithm.batch_size")
    replay = make_replay_buffer(algo.buffer_size, len(seeds), algo.batch_size, names=names)

    def per_seed_step(params: list[torch.Tensor], lr: float, clip: float) -> PerSeedStep:
        return PerSeedStep(make_optimizer("adam", params, {"lr": lr}, 1), clip, 1)

    update = ReplayUpdate(
        loss,
        replay,
        per_seed_step(loss.actor_parameters(), algo.actor_lr, algo.max_grad_norm),
        per_seed_step(loss.critic_parameters(), algo.critic_lr, algo.max_grad_norm),
        per_seed_step([loss.log_alpha], algo.alpha_lr, math.inf) if algo.auto_alpha else None,
        tau=algo.tau,
        policy_delay=algo.policy_delay,
    )
    dual = OmegaConf.to_container(algo.dual)
    multiplier = LagrangeMultiplier(
        constraints, make_dual_rule(dual.pop("rule"), dual), algo.max_multiplier, (len(seeds),),
        initial_multiplier=algo.initial_multiplier,
    ).to(device)  # fmt: skip

    # collection: TorchRL's collector, one batch of envs × steps per iteration (envs reset at each)
    frames = env.batch_size.numel() * steps_per_env
    collector = make_collector("single", env, policy, frames_per_batch=frames, env_dim=1, device=device)
    estimator = EpisodeEstimator(algo.gamma, (len(seeds),), len(constraints), cfg.cost_window)
    run = OffPolicyPrimalDual(
        env, collector, policy, estimator, multiplier, update, seeds=seeds, reseed=True, device=device
    )
    per_seed = frames // len(seeds)
    schedule = OffPolicySchedule(
        updates=updates_per_batch(algo.utd_ratio, per_seed),
        warmup_iterations=math.ceil(check_count(algo.init_random_frames, "init_random_frames", minimum=0) / per_seed),
        dual_signal=algo.dual_signal,
        dual_steps=algo.dual_steps,
        q_cost_scale=q_cost_scale(algo.cost_gamma, steps_per_env),
    )
    return run, schedule


def train(
    run: OffPolicyPrimalDual, schedule: OffPolicySchedule, iterations: int, records: RunRecords, progress: bool = False
) -> None:
    """The loop, every seed at once, from the checkpoint's iteration (docs/off_policy.md §protocol); ``records``
    writes each iteration's row, evaluation, checkpoint and ``policy.pt``."""
    start = records.resume(run)
    update = run.primal_update
    for t in tqdm(range(start, iterations), desc="off_policy", disable=not progress):
        tic, cpu = time.perf_counter(), time.process_time()
        run.seed_iteration(t)  # every draw of iteration t from (seed, t): actions, replay indices, noise, resets
        run.actor.warm = t < schedule.warmup_iterations  # uniform actions, no updates
        data = run.collect()  # [seeds, envs, steps]
        estimates = run.estimate(t, data)  # episode returns and costs, the windowed Ĉ
        cost_hat, lam = run.cost_estimate(estimates), run.multiplier.value.clone()
        update.extend(data)  # the transitions into the replay buffer
        diagnostics = {"diverged": torch.zeros_like(run.alive)}
        if not run.actor.warm:  # gradient steps on replayed minibatches, λ's dual steps between them
            update.start(dead=~run.alive)
            for chunk in schedule.chunks:  # all the steps, or one (OmniSafe's dual step after every update)
                update.step(chunk, run.multiplier.value)
                signal = schedule.cost_signal(cost_hat, update.latest)
                if signal is not None:
                    run.dual_step(signal)
            diagnostics = update.finish()  # each seed's mean losses, and the seeds that diverged
        diagnostics = run.primal_done(t, diagnostics)
        records.end_iteration(t, run, estimates, lam, diagnostics, tic, cpu)  # the row, evaluation, checkpoint


def main(cfg: DictConfig, run_dir: Path) -> float:
    """Train in the run directory (``safe_control``'s files: ``metrics.csv``, ``eval.csv``, ``best_policy.pt``,
    ``policy.pt``, ``complete.json``); the run's score."""
    check_settings(cfg, OFF_POLICY, required=OFF_POLICY_REQUIRED)  # every setting's range, before any work
    return run_in(cfg, run_dir, build, train)


def experiment(cfg: dict, run_dir: Path) -> float:
    try:
        return main(OmegaConf.create(cfg), run_dir)
    except ValueError as error:  # a bad value: one line naming the parameter, no traceback
        raise ConfigError(str(error)) from error


@hydra.main(config_path="config/safe_control", config_name="off_policy", version_base=None)
def app(cfg: DictConfig) -> float:
    value = run_job("off_policy", experiment, cfg)
    return -math.inf if value is None else value


if __name__ == "__main__":
    exit_if_launcher_unavailable("off_policy")
    preflight("off_policy")
    app()
