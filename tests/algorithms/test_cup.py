"""CUP's two stages (docs/algorithms.md §CUP): the recipe's loop written out and ``StagedUpdate``'s one call give the
same networks, a seed that diverges in the first stage sits out the second, and the stages' state resumes."""

import torch

from tests.conftest import CARTPOLE, CRITIC, NET
from torchrl_cmdp.algorithms import get_algorithm
from torchrl_cmdp.io.checkpoint import Checkpoints, MetricsCSV

STEPS = 25


def _run():
    from torchrl_cmdp.envs.safe import constraints_of, make_cartpole
    from torchrl_cmdp.estimators.advantages import ConstrainedGAE
    from torchrl_cmdp.estimators.on_policy import GAEEpisodeEstimator
    from torchrl_cmdp.modules.networks import make_actor, make_critic
    from torchrl_cmdp.modules.sampling import PerProblemSampler
    from torchrl_cmdp.objectives import ConstrainedCriticLoss
    from torchrl_cmdp.optim import ProblemAdam
    from torchrl_cmdp.trainers import OnPolicyPrimalDual, make_collector

    env = make_cartpole(problems=2, envs_per_seed=2, **CARTPOLE)
    actor = make_actor(4, env.action_spec, seeds=[1, 2], **{**NET, "num_cells": [8]})
    critic, cost_critic = (
        make_critic(4, 1, "state_value", seeds=[1, 2], **{**CRITIC, "num_cells": [8]}),
        make_critic(4, 2, "cost_value", seeds=[1, 2], **{**CRITIC, "num_cells": [8]}),
    )
    critic_loss = ConstrainedCriticLoss(critic, cost_critic, reduction="none", functional=False)
    preset = get_algorithm("cup").defaults("neural")
    preset["minibatch_size"], preset["projection"]["epochs"] = 2 * STEPS, 3
    parts = get_algorithm("cup").neural(
        actor, critic_loss, ProblemAdam(critic_loss.parameters(), lr=1e-3), constraints_of(env), (2,), 2 * STEPS,
        "cpu", **preset,
    )  # fmt: skip
    policy = PerProblemSampler(actor, 2)  # each seed's actions from its own stream, as the recipe's
    collector = make_collector("single", env, policy, frames_per_batch=2 * 2 * STEPS)
    estimator = GAEEpisodeEstimator(ConstrainedGAE(critic, cost_critic), (2,), 2)
    return OnPolicyPrimalDual(
        env, collector, policy, estimator, parts.multiplier, parts.primal_update, seeds=[1, 2], reseed=True,
        device="cpu",
    )  # fmt: skip


def test_the_recipes_loop_and_the_staged_update_give_the_same_networks():
    from safe_control import train

    written, called = _run(), _run()
    metrics = MetricsCSV(None, {}, [{"seed": s} for s in written.seeds])
    train(written, "next", 2, metrics, Checkpoints(None, 0))
    for t in range(2):  # the same stages through StagedUpdate.forward (OnPolicyPrimalDual.primal_step)
        called.seed_iteration(t)
        data = called.collect()
        estimates = called.estimate(t, data)
        called.dual_step(called.cost_estimate(estimates))
        diagnostics = called.primal_step(t, data, estimates)
    written.shutdown(), called.shutdown()
    for a, b in zip(written.actor.actor.parameters(), called.actor.actor.parameters(), strict=True):
        assert torch.equal(a, b)
    assert diagnostics["projection_epochs_run"].min() >= 1  # the projection stepped
    last = [r for r in metrics.rows if r["iteration"] == 1]
    assert [float(r["projection_loss_objective"]) for r in last] == diagnostics["projection_loss_objective"].tolist()


def test_a_seed_that_diverges_in_the_reward_step_sits_out_the_projection_and_the_state_resumes():
    run = _run()
    update = run.primal_update
    first, second = update.stages
    forward = first.primal_loss.forward

    def poisoned(td):  # seed 1's reward-step loss is NaN
        out = forward(td)
        loss = out.get("loss_objective").clone()
        loss[1] = float("nan")
        return out.set("loss_objective", loss)

    first.primal_loss.forward = poisoned
    run.seed_iteration(0)
    data = run.collect()
    before = [p.detach().clone() for p in run.actor.actor.parameters()]
    diagnostics = run.primal_step(0, data, run.estimate(0, data))
    run.shutdown()
    assert run.diverged_at.tolist() == [-1, 0]
    assert diagnostics["projection_epochs_run"].tolist()[1] == 0  # seed 1 sat the projection out
    for p, old in zip(run.actor.actor.parameters(), before, strict=True):
        assert torch.equal(p[1], old[1]) and not torch.equal(p[0], old[0])  # seed 1 as before, seed 0 trained
    again = _run()
    again.load_state_dict(run.state_dict())
    again.shutdown()
    assert again.primal_update.state_dict().keys() == {"stage_0", "stage_1"}
    assert "critics" not in again.primal_update.stages[1].state_dict()  # the projection trains no critics
