"""The on-policy protocol through the recipe's loop (``recipes/safe_control.py`` ``train``) on known estimates: what
the dual step sees, which λ the primal update gets under each timing, how a flagged problem is isolated; and the
registry's neural entries."""

from dataclasses import dataclass

import pytest
import torch
from tensordict import TensorDict

from tests.conftest import CARTPOLE, NET
from torchrl_cmdp.algorithms import algorithms_with, check_hyperparameters, get_algorithm
from torchrl_cmdp.envs.safe import constraints_of, make_cartpole
from torchrl_cmdp.io.checkpoint import Checkpoints, MetricsCSV
from torchrl_cmdp.keys import KeyedModule
from torchrl_cmdp.modules import LagrangeMultiplier, ProjectedGradientDescent
from torchrl_cmdp.modules.networks import make_actor
from torchrl_cmdp.trainers import OnPolicyPrimalDual, make_collector

COST = torch.tensor([[30.0, 2.0], [5.0, 40.0]], dtype=torch.float64)  # Ĉ of the two problems


class FixedEstimates(KeyedModule):
    """An estimator whose estimates are known: ``Ĉ = COST``; problem 1 flagged non-finite at ``flag_at``. Its keys
    are renamed, so the trainer must read them under the estimator's names."""

    @dataclass
    class _AcceptedKeys:
        cost_estimate: str = "cost_estimate"
        finite: str = "finite"

    def __init__(self, flag_at: int | None = None) -> None:
        super().__init__()
        self.flag_at, self.calls = flag_at, 0
        self.set_keys(cost_estimate="c_hat", finite="healthy")
        self.metric_keys = ("c_hat",)

    def forward(self, data):
        finite = torch.tensor([True, self.calls != self.flag_at])
        self.calls += 1
        return TensorDict(c_hat=COST.clone(), healthy=finite, batch_size=[2])


class RecordingUpdate:
    """A primal update that records what the recipe's loop gives it (``LossEpochs.begin``'s arguments) and runs no
    epoch."""

    trust_region = None

    @property
    def stages(self):
        return (self,)

    def __init__(self) -> None:
        self.seen: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []

    def begin(self, data, estimates, multiplier, dead):
        assert data.shape == (2, 2, 5)  # [P, N, T] as collected
        self.seen.append((estimates["c_hat"].clone(), multiplier.clone(), dead.clone()))
        return self

    def epochs(self):
        return iter(())

    def finish(self):
        return {"diverged": torch.zeros(2, dtype=torch.bool)}


def _trainer(timing: str, flag_at: int | None = None):
    env = make_cartpole(problems=2, envs_per_seed=2, **CARTPOLE)
    constraints = constraints_of(env)
    multiplier = LagrangeMultiplier(
        constraints, ProjectedGradientDescent(0.5), 100.0, batch_shape=(2,), initial_multiplier=1.0
    )
    update = RecordingUpdate()
    actor = make_actor(4, env.action_spec, seeds=[1, 2], **{**NET, "num_cells": [8]})
    collector = make_collector("single", env, actor, frames_per_batch=2 * 2 * 5)
    trainer = OnPolicyPrimalDual(
        env, collector, actor, FixedEstimates(flag_at), multiplier, update, seeds=[1, 2], reseed=True, device="cpu"
    )
    d = constraints.thresholds(COST)
    return trainer, update, d


def _iterate(trainer, timing: str, iterations: int) -> list[dict]:
    """``iterations`` iterations of the recipe's loop; the rows (λ_t as ``lam_k``, the violation as ``cv_k``)."""
    from safe_control import train

    from reproduction.neural_runs import RunRecords

    metrics = MetricsCSV(None, {}, [{"seed": s} for s in trainer.seeds])
    train(trainer, timing, iterations, RunRecords(metrics, Checkpoints(None, 0)))
    return metrics.rows


def _column(rows: list[dict], iteration: int, name: str) -> torch.Tensor:
    """``[seeds, K]`` of the ``<name>_k`` columns at ``iteration``."""
    at = [r for r in rows if r["iteration"] == iteration]
    return torch.tensor([[r[f"{name}_{k}"] for k in range(2)] for r in at], dtype=torch.float64)


@pytest.mark.parametrize("timing", ["current", "next"])
def test_the_primal_update_gets_the_lambda_of_its_timing(timing):
    trainer, update, d = _trainer(timing)
    lam0 = torch.ones(2, 2, dtype=torch.float64)
    lam1 = (lam0 + 0.5 * (COST - d)).clamp(0.0, 100.0)  # a cost: λ ← λ + α (Ĉ − d), projected on [0, 100]
    lam2 = (lam1 + 0.5 * (COST - d)).clamp(0.0, 100.0)
    rows = _iterate(trainer, timing, 2)
    trainer.shutdown()
    assert torch.allclose(_column(rows, 0, "lam"), lam0) and torch.allclose(_column(rows, 1, "lam"), lam1)  # λ_t
    assert torch.allclose(_column(rows, 0, "cv"), COST - d)
    given = [lam for _, lam, _ in update.seen]
    expected = [lam0, lam1] if timing == "current" else [lam1, lam2]
    assert all(torch.allclose(g, e) for g, e in zip(given, expected, strict=True))
    assert torch.allclose(trainer.multiplier.value, lam2)


def test_a_flagged_problem_is_isolated_and_the_other_goes_on():
    trainer, update, d = _trainer("current", flag_at=1)
    rows = _iterate(trainer, "current", 3)
    trainer.shutdown()
    assert [r["seed"] for r in rows] == [1, 2, 1, 1]  # problem 1's rows end when it is flagged
    assert trainer.diverged_at.tolist() == [-1, 1] and trainer.alive.tolist() == [True, False]
    assert [dead.tolist() for _, _, dead in update.seen] == [[False, False], [False, True], [False, True]]
    # from iteration 1 on, problem 1's estimates are zero (harmless), problem 0's untouched
    assert torch.equal(update.seen[0][0], COST)
    for cost, _, _ in update.seen[1:]:
        assert torch.equal(cost[0], COST[0]) and not cost[1].any()
    # problem 1's one dual step (Ĉ at iteration 0); from its isolation on its λ stays (docs/conventions.md §divergence)
    lam = (torch.ones(2, dtype=torch.float64) + 0.5 * (COST[1] - d)).clamp(0.0, 100.0)  # [0, 17.7]
    assert torch.equal(trainer.multiplier.value[1], lam)


def test_the_state_dict_resumes_the_iteration_count_and_the_isolation():
    trainer, _, _ = _trainer("next", flag_at=0)
    _iterate(trainer, "next", 1)
    state = trainer.state_dict()
    again, _, _ = _trainer("next")
    again.load_state_dict(state)
    trainer.shutdown(), again.shutdown()
    assert again.diverged_at.tolist() == [-1, 0] and again.frames == trainer.frames == 5 * 2
    assert torch.equal(again.multiplier.value, trainer.multiplier.value)


def test_the_registry_holds_every_algorithm_with_its_policy_kinds():
    assert algorithms_with("tabular") == algorithms_with("linear") == ["smdpo", "gda", "cbp"]
    assert algorithms_with("neural") == [
        "smdpo",
        "gda",
        "cbp",
        "smdpo_cocob",
        "ppo_lag",
        "ppo_pid",
        "crpo",
        "cpo",
        "focops",
        "cup",
    ]
    for name, optimizer, rule in (("gda", "natural_gradient", "gradient"), ("cbp", "cocob", "cocob")):
        preset = get_algorithm(name).defaults("neural")
        assert preset["actor_optimizer"]["name"] == optimizer and preset["dual"]["rule"] == rule
    assert "lr" not in get_algorithm("cbp").defaults("neural")["actor_optimizer"]  # no learning rate anywhere
    with pytest.raises(ValueError, match="'ppo_lag' has no tabular form; the tabular ones: smdpo, gda, cbp"):
        check_hyperparameters("ppo_lag")
    preset = get_algorithm("ppo_pid").defaults("neural")
    assert preset["primal"]["loss"] == "ppo_clip" and preset["dual"]["rule"] == "pid"
    # a nested override merges into its section (the loss name and its other hyperparameters stay)
    hp = check_hyperparameters("smdpo", {"primal": {"eta": 0.5}, "epochs": 3}, setting="neural")
    assert hp["primal"] == {"loss": "smdpo", "eta": 0.5, "kl_estimator": "ratio", "clip_epsilon": 0.29}
    assert hp["epochs"] == 3
    with pytest.raises(ValueError, match=r"unknown hyperparameter\(s\) \['eta'\] for algorithm 'ppo_lag'"):
        check_hyperparameters("ppo_lag", {"eta": 1.0}, setting="neural")


def test_the_collectors_batches_are_torchrls_without_its_trajectory_ids():
    """``make_collector`` turns off TorchRL's per-step trajectory ids (nothing here reads them): the same seeded
    batch as TorchRL's default collector, every key and value, less ``("collector", "traj_ids")``."""
    from torchrl.collectors import Collector

    batches = []
    for collector_of in (
        lambda env, actor: make_collector("single", env, actor, frames_per_batch=2 * 2 * 30),
        lambda env, actor: Collector(
            env,
            actor,
            frames_per_batch=2 * 2 * 30,
            total_frames=-1,
            reset_at_each_iter=True,
            auto_register_policy_transforms=False,
        ),
    ):
        env = make_cartpole(problems=2, envs_per_seed=2, **CARTPOLE)
        actor = make_actor(4, env.action_spec, seeds=[1, 2], **{**NET, "num_cells": [8]})
        env.set_seed(7)
        torch.manual_seed(7)
        collector = collector_of(env, actor)
        batches.append(collector.next())
        collector.shutdown()
    ours, torchrls = batches
    assert ("collector", "traj_ids") in torchrls.keys(True) and ("collector", "traj_ids") not in ours.keys(True)
    assert bool(ours["next", "done"].any())  # episodes ended inside the batch: the ids would have moved on
    torchrls = torchrls.exclude(("collector", "traj_ids"))
    assert set(ours.keys(True, True)) == set(torchrls.keys(True, True))
    for key in ours.keys(True, True):
        assert torch.equal(ours[key], torchrls[key]), key
