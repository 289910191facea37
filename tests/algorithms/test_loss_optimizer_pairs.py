"""Every primal loss × actor optimiser pair of the registry: a pair that fits is built and stepped once on a
collected batch; one that does not is refused when the run is built, in one line naming the losses that fit
(docs/algorithms.md §protocol)."""

import itertools

import pytest
import torch

from tests.algorithms.cartpole_runs import STEPS, cartpole_run
from torchrl_cmdp.algorithms import get_algorithm
from torchrl_cmdp.algorithms.neural import ACTOR_OPTIMIZERS, PRIMAL_LOSSES, TRUST_REGION_LOSSES, TRUST_REGION_OPTIMIZERS

#: the preset whose section gives each loss's and each optimiser's hyperparameters
LOSS_PRESETS = {"smdpo": "smdpo", "ppo_clip": "ppo_lag", "policy_gradient": "gda", "focops": "focops"}
OPTIMIZER_PRESETS = {"adam": "ppo_lag", "natural_gradient": "gda", "cpo": "cpo", "cocob": "cbp"}
PAIRS = list(itertools.product(PRIMAL_LOSSES, ACTOR_OPTIMIZERS))


def _preset(loss: str, optimizer: str) -> dict:
    """The optimiser's preset with the loss's section, one epoch of one minibatch."""
    preset = get_algorithm(OPTIMIZER_PRESETS[optimizer]).defaults("neural")
    preset["primal"] = get_algorithm(LOSS_PRESETS[loss]).defaults("neural")["primal"]
    preset["epochs"], preset["minibatch_size"] = 1, 2 * STEPS
    return preset


def test_the_trust_region_losses_are_the_losses_that_make_a_trust_region_problem():
    from torchrl_cmdp.optim import TrustRegionLoss

    fit = []
    for loss in PRIMAL_LOSSES:
        run = cartpole_run("ppo_lag", _preset(loss, "adam"))
        run.shutdown()
        if isinstance(run.primal_update.primal_loss, TrustRegionLoss):
            fit.append(loss)
    assert tuple(fit) == TRUST_REGION_LOSSES


@pytest.mark.parametrize(("loss", "optimizer"), PAIRS)
def test_every_fit_pair_steps_once_and_every_unfit_pair_is_named(loss, optimizer):
    if optimizer in TRUST_REGION_OPTIMIZERS and loss not in TRUST_REGION_LOSSES:
        with pytest.raises(ValueError, match=rf"^algorithm.actor_optimizer.name={optimizer} needs a primal loss .*"
                           rf"algorithm.primal.loss=policy_gradient, got '{loss}'"):  # fmt: skip
            cartpole_run("ppo_lag", _preset(loss, optimizer))
        return
    run = cartpole_run("ppo_lag", _preset(loss, optimizer))
    actor = run.actor.actor
    before = [p.detach().clone() for p in actor.parameters()]
    run.seed_iteration(0)
    data = run.collect()
    diagnostics = run.primal_step(0, data, run.estimate(0, data))
    run.shutdown()
    assert run.alive.all() and torch.isfinite(diagnostics["kl_approx"]).all()
    moved = [(a - p).flatten(1).abs().amax(-1) > 0 for a, p in zip(before, actor.parameters(), strict=True)]
    assert torch.stack(moved).any(0).all()  # both seeds' actors stepped
