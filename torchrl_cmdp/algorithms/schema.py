"""The allowed values of every neural preset's hyperparameters, one rule per setting (docs/neural.md §presets):
``check_hyperparameters(name, hp, "neural")`` checks them before any part is built, so a bad value is one line
naming ``algorithm.<setting>``, what is allowed and the value (docs/conventions.md §bad input)."""

from __future__ import annotations

from torchrl_cmdp.conf.checks import Choice, Count, Flag, NonNegative, Number, Optional, Positive, Rule
from torchrl_cmdp.objectives.common import KL_ESTIMATORS
from torchrl_cmdp.optim.cpo import COST_HORIZONS


def neural_schema(
    primal_losses: tuple[str, ...],
    optimizers: tuple[str, ...],
    dual_rules: tuple[str, ...],
    dual_optimizers: tuple[str, ...],
) -> dict:
    """The rules, given the registry's names of the primal losses, actor optimisers, dual rules and the dual rule's
    optimisers."""
    unit_open = Number(0.0, 1.0, low_open=True, high_open=True)
    schema: dict[str, Rule] = {
        # the primal loss
        "primal.loss": Choice(primal_losses),
        "primal.eta": Positive(),
        "primal.clip_epsilon": Optional(unit_open),
        "primal.kl_estimator": Choice(KL_ESTIMATORS),
        "primal.kl_approx": Choice(KL_ESTIMATORS),
        "primal.entropy_coeff": NonNegative(),
        "primal.temperature": Positive(),
        "primal.kl_bound": Positive(),
        "projection.cost_scale": Positive(),
        "projection.epochs": Count(),
        # the policy step's optimiser
        "actor_optimizer.name": Choice(optimizers),
        "actor_optimizer.lr": Positive(),
        "actor_optimizer.eps": Positive(),
        "actor_optimizer.alpha": Positive(),
        "actor_optimizer.faithful": Flag(),
        "actor_optimizer.max_kl": Positive(),
        "actor_optimizer.damping": NonNegative(),
        "actor_optimizer.cg_iters": Count(),
        "actor_optimizer.backtrack_coeff": unit_open,
        "actor_optimizer.backtrack_steps": Count(),
        "actor_optimizer.fisher_subsample": Count(),
        "actor_optimizer.cost_horizon": Choice(tuple(COST_HORIZONS)),
        # the epochs
        "epochs": Count(),
        "minibatch_size": Count(),
        "max_grad_norm": Optional(Positive()),
        "target_kl": Optional(Positive()),
        "kl_check": Choice(("epoch", "minibatch")),
        # the dual step
        "dual.rule": Choice(dual_rules),
        "dual.lr": Positive(),
        "dual.optimizer": Choice(dual_optimizers),
        "dual.alpha": Positive(),
        "dual.faithful": Flag(),
        "dual.restart": Flag(),
        "dual.projected": Flag(),
        "dual.k_p": NonNegative(),
        "dual.k_i": NonNegative(),
        "dual.k_d": NonNegative(),
        "dual.d_delay": Count(),
        "dual.p_ema": Number(0.0, 1.0, high_open=True),
        "dual.d_ema": Number(0.0, 1.0, high_open=True),
        "dual.tolerance": NonNegative(),
        "initial_multiplier": NonNegative(),
        "max_multiplier": Number(0.0, low_open=True, finite=False),  # inf: λ uncapped
        "multiplier_timing": Choice(("next", "current")),
        # the Lagrangian advantage
        "lagrangian.standardize": Flag(),
        "lagrangian.rescale": Flag(),
        "lagrangian.switch": Flag(),
    }
    return schema
