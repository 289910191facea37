"""The allowed values of the recipes' own settings (the run, the env, the networks), checked before any work
(docs/conventions.md §bad input); the algorithms' hyperparameters have theirs in
:mod:`torchrl_cmdp.algorithms.schema`."""

from __future__ import annotations

from torchrl_cmdp.conf.checks import Choice, Count, Flag, ListOf, NonNegative, Number, Optional, Positive, Rule

#: ``recipes/safe_control.py``: the run, the networks, GAE, the collector and the env settings of every env config
SAFE_CONTROL: dict[str, Rule] = {
    "seeds": ListOf(Count(0)),
    "iterations": Count(),
    "threads": Count(),
    "checkpoint_every": Count(0),
    "resume": Flag(),
    "progress": Flag(),
    "figure": Flag(),
    "logger": Choice(("csv", "tensorboard", "wandb", "mlflow")),
    "eval_every": Count(0),
    "eval_episodes": Count(),
    "cost_window": Count(),
    "score_tail": Count(),
    "network.num_cells": ListOf(Count()),
    "network.activation": Choice(("tanh", "relu", "elu")),
    "network.distribution": Choice(("normal", "tanh_normal")),
    "network.init_std": Positive(),
    "critic.lr": Positive(),
    "gae.gamma": Number(0.0, 1.0, low_open=True),
    "gae.lmbda": Number(0.0, 1.0, low_open=True),  # TorchRL 0.14.1's vectorised GAE fails at λ = 0
    "collector.kind": Choice(("single", "multi", "ray")),
    "collector.workers": Count(),
    "env.envs_per_seed": Count(),
    "env.steps_per_env": Count(),
    "env.budgets": ListOf(NonNegative()),
    "env.normalize_observations": Flag(),
    "env.eval_every": Count(0),
    "env.max_episode_steps": Optional(Count()),
    "env.sense": Choice(("cost", "utility")),
    "env.v_max": Optional(Positive()),
    "env.effort_threshold": Optional(NonNegative()),
}
#: ``recipes/off_policy.py``: the run and env settings it shares with safe_control, the networks and SAC-Lagrangian's
#: hyperparameters (the dual rule's are checked where it is built)
OFF_POLICY: dict[str, Rule] = {
    **{k: v for k, v in SAFE_CONTROL.items() if not k.startswith(("gae.", "critic.", "collector."))},
    "algorithm.gamma": Number(0.0, 1.0, low_open=True, high_open=True),
    "algorithm.cost_gamma": Number(0.0, 1.0, low_open=True),
    "algorithm.alpha": Positive(),
    "algorithm.auto_alpha": Flag(),
    "algorithm.alpha_lr": Positive(),
    "algorithm.actor_lr": Positive(),
    "algorithm.critic_lr": Positive(),
    "algorithm.max_grad_norm": Positive(),
    "algorithm.tau": Number(0.0, 1.0, low_open=True),
    "algorithm.policy_delay": Count(),
    "algorithm.critic_members": Count(),
    "algorithm.batch_size": Count(),
    "algorithm.buffer_size": Count(),
    "algorithm.utd_ratio": Positive(),
    "algorithm.init_random_frames": Count(0),
    "algorithm.rescale": Flag(),
    "algorithm.initial_multiplier": NonNegative(),
    "algorithm.max_multiplier": Positive(),
    "algorithm.dual_signal": Choice(("episode_cost", "q_cost")),
    "algorithm.dual_steps": Choice(("per_update", "per_iteration")),
}
OFF_POLICY_REQUIRED = tuple(
    name
    for name, rule in OFF_POLICY.items()
    if not isinstance(rule, Optional) and name not in ("env.sense", "env.eval_every")
)
#: the settings a safe_control run cannot do without: all but the env settings of one env config only
SAFE_CONTROL_REQUIRED = tuple(
    name
    for name, rule in SAFE_CONTROL.items()
    if not isinstance(rule, Optional) and name not in ("env.sense", "env.eval_every")
)
