"""Every primal loss × actor optimiser pair of the registry: a pair that fits is built and stepped once on a
collected batch; one that does not is refused when the run is built, in one line naming the losses that fit
(docs/algorithms.md §protocol)."""

import itertools

import pytest
import torch

from tests.conftest import CARTPOLE, CRITIC, NET
from torchrl_cmdp.algorithms import get_algorithm
from torchrl_cmdp.algorithms.neural import ACTOR_OPTIMIZERS, PRIMAL_LOSSES, TRUST_REGION_LOSSES, TRUST_REGION_OPTIMIZERS

#: the preset whose section gives each loss's and each optimiser's hyperparameters
LOSS_PRESETS = {"smdpo": "smdpo", "ppo_clip": "ppo_lag", "policy_gradient": "gda", "focops": "focops"}
OPTIMIZER_PRESETS = {"adam": "ppo_lag", "natural_gradient": "gda", "cpo": "cpo", "cocob": "cbp"}
PAIRS = list(itertools.product(PRIMAL_LOSSES, ACTOR_OPTIMIZERS))
STEPS = 25  # per env and iteration: 2 envs per seed, 50 samples per seed


def _parts(loss: str, optimizer: str):
    from torchrl_cmdp.envs.safe import constraints_of, make_cartpole
    from torchrl_cmdp.modules.networks import make_actor, make_critic
    from torchrl_cmdp.objectives import ConstrainedCriticLoss
    from torchrl_cmdp.optim import ProblemAdam

    env = make_cartpole(problems=2, envs_per_seed=2, **CARTPOLE)
    actor = make_actor(4, env.action_spec, seeds=[1, 2], **{**NET, "num_cells": [8]})
    critic, cost_critic = (
        make_critic(4, 1, "state_value", seeds=[1, 2], **{**CRITIC, "num_cells": [8]}),
        make_critic(4, 2, "cost_value", seeds=[1, 2], **{**CRITIC, "num_cells": [8]}),
    )
    critic_loss = ConstrainedCriticLoss(critic, cost_critic, reduction="none", functional=False)
    preset = get_algorithm(OPTIMIZER_PRESETS[optimizer]).defaults("neural")
    preset["primal"] = get_algorithm(LOSS_PRESETS[loss]).defaults("neural")["primal"]
    preset["epochs"], preset["minibatch_size"] = 1, 2 * STEPS
    parts = get_algorithm("ppo_lag").neural(
        actor, critic_loss, ProblemAdam(critic_loss.parameters(), lr=1e-3), constraints_of(env), (2,),
        2 * STEPS, "cpu", **preset,
    )  # fmt: skip
    return env, actor, critic, cost_critic, parts


def test_the_trust_region_losses_are_the_losses_that_make_a_trust_region_problem():
    from torchrl_cmdp.optim import TrustRegionLoss

    fit = []
    for loss in PRIMAL_LOSSES:
        _, _, _, _, parts = _parts(loss, "adam")
        if isinstance(parts.primal_update.primal_loss, TrustRegionLoss):
            fit.append(loss)
    assert tuple(fit) == TRUST_REGION_LOSSES


@pytest.mark.parametrize(("loss", "optimizer"), PAIRS)
def test_every_fit_pair_steps_once_and_every_unfit_pair_is_named(loss, optimizer):
    from torchrl_cmdp.estimators.advantages import ConstrainedGAE
    from torchrl_cmdp.estimators.on_policy import GAEEpisodeEstimator
    from torchrl_cmdp.trainers import OnPolicyPrimalDual, make_collector

    if optimizer in TRUST_REGION_OPTIMIZERS and loss not in TRUST_REGION_LOSSES:
        with pytest.raises(ValueError, match=rf"^algorithm.actor_optimizer.name={optimizer} needs a primal loss .*"
                           rf"algorithm.primal.loss=policy_gradient, got '{loss}'"):  # fmt: skip
            _parts(loss, optimizer)
        return
    env, actor, critic, cost_critic, parts = _parts(loss, optimizer)
    estimator = GAEEpisodeEstimator(ConstrainedGAE(critic, cost_critic), (2,), 2)
    collector = make_collector("single", env, actor, frames_per_batch=2 * 2 * STEPS)
    run = OnPolicyPrimalDual(
        env, collector, actor, estimator, parts.multiplier, parts.primal_update, seeds=[1, 2], reseed=True,
        device="cpu",
    )  # fmt: skip
    before = [p.detach().clone() for p in actor.parameters()]
    run.seed_iteration(0)
    data = run.collect()
    diagnostics = run.primal_step(0, data, run.estimate(0, data))
    run.shutdown()
    assert run.alive.all() and torch.isfinite(diagnostics["kl_approx"]).all()
    moved = [(a - p).flatten(1).abs().amax(-1) > 0 for a, p in zip(before, actor.parameters(), strict=True)]
    assert torch.stack(moved).any(0).all()  # both seeds' actors stepped
