"""CUP's two stages (docs/algorithms.md §CUP): the recipe's loop written out and ``StagedUpdate``'s one call give the
same networks, a seed that diverges in the first stage sits out the second, and the stages' state resumes."""

import torch

from tests.algorithms.cartpole_runs import STEPS, cartpole_run
from torchrl_cmdp.algorithms import get_algorithm
from torchrl_cmdp.io.checkpoint import Checkpoints, MetricsCSV


def _run():
    preset = get_algorithm("cup").defaults("neural")
    preset["minibatch_size"], preset["projection"]["epochs"] = 2 * STEPS, 3
    return cartpole_run("cup", preset)


def test_the_recipes_loop_and_the_staged_update_give_the_same_networks():
    from safe_control import train

    from reproduction.neural_runs import RunRecords

    written, called = _run(), _run()
    metrics = MetricsCSV(None, {}, [{"seed": s} for s in written.seeds])
    train(written, "next", 2, RunRecords(metrics, Checkpoints(None, 0)))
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
