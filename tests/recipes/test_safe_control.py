"""The neural-network recipe end to end: every preset, exact resume after SIGKILL, bad input, levels."""

import csv
import random
import re

import pytest
import torch
from hydra.errors import HydraException
from safe_control import experiment as safe_control_experiment

from reproduction.runs import ConfigError
from tests.conftest import CARTPOLE, CRITIC, NET, compose_recipe, kill_after_rows, run_recipe
from torchrl_cmdp.io.checkpoint import TIMING_COLUMNS

pytestmark = pytest.mark.slow  # end-to-end recipe runs (CI runs them: pytest -m 'not slow' skips them)

#: a small, fast configuration (2 seeds × 4 envs × 50 steps per iteration)
SMALL = (
    "seeds=[1,2]",
    "env.envs_per_seed=4",
    "env.steps_per_env=50",
    "algorithm.minibatch_size=50",
    "algorithm.epochs=2",
    "figure=false",
    "progress=false",
)


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _without_time(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.mark.parametrize("preset", ["smdpo", "smdpo_cocob", "ppo_lag", "ppo_pid"])
def test_every_preset_runs_and_writes_tidy_metrics(tmp_path, preset):
    out = tmp_path / "run"
    safe_control_experiment(compose_recipe("safe_control", f"algorithm={preset}", "iterations=3", *SMALL), out)
    rows = _rows(out / "metrics.csv")
    assert len(rows) == 2 * 3 and {r["seed"] for r in rows} == {"1", "2"}
    expected = {
        "algorithm",
        "env",
        "seed",
        "iteration",
        "frames",
        "return",
        "episode_return",
        "episode_cost_0",
        "episode_cost_1",
        "cv_0",
        "cv_1",
        "lam_0",
        "lam_1",
        "loss_objective",
        "loss_critic",
        "loss_cost_critic",
        "kl_approx",
        "entropy",
        "seconds",
        "cpu_seconds",
        "eval_seconds",
    }
    assert expected <= set(rows[0])
    assert all(r["algorithm"] == preset for r in rows)
    assert [int(r["frames"]) for r in rows if r["seed"] == "1"] == [200, 400, 600]  # 4 envs × 50 steps
    for r in rows:  # cv is the cost-form violation Ĉ − d, λ stays in [0, λ_max]
        assert float(r["cv_1"]) == pytest.approx(float(r["cost_estimate_1"]) - 6.6, abs=1e-9)
        assert 0.0 <= float(r["lam_0"]) <= 100.0


def test_a_killed_run_resumes_to_the_same_metrics(tmp_path):
    """2k iterations straight vs k + SIGKILL (at a seeded later iteration) + resume: identical metrics. Killed in a
    process of its own; run straight and resumed (``resume=true``) in this one."""
    args = ("iterations=8", "checkpoint_every=4", "algorithm=smdpo_cocob", *SMALL)
    straight = tmp_path / "straight"
    safe_control_experiment(compose_recipe("safe_control", *args), straight)
    killed = tmp_path / "killed"
    kill_after = random.Random("safe_control resume").choice([5, 6])  # seeded; iterations 4, 5 follow the checkpoint
    kill_after_rows("safe_control", args, killed, rows=2 * kill_after, cwd=tmp_path)
    before = _rows(killed / "metrics.csv")
    assert len(before) < 2 * 8
    safe_control_experiment(compose_recipe("safe_control", *args, "resume=true"), killed)
    after = _rows(killed / "metrics.csv")
    assert after[: 2 * 4] == before[: 2 * 4]  # the checkpoint's iterations kept, their times included: not re-run
    assert _without_time(_rows(killed / "metrics.csv")) == _without_time(_rows(straight / "metrics.csv"))


def test_a_killed_gymnasium_task_resumes_to_the_same_rows_evaluations_and_policies(tmp_path):
    """HalfCheetah velocity, 3 seeds batched, 4 iterations with a checkpoint after each and an evaluation every 2
    (100-step episodes: one ends in each iteration, and an evaluation is 2 × 100 steps): SIGKILLed after its second
    iteration and resumed, its metrics (``seconds`` aside), ``eval.csv`` and policy files equal an uninterrupted
    run's."""
    args = (
        *("env=halfcheetah_velocity", "seeds=[1,2,3]", "iterations=4", "checkpoint_every=1", "eval_every=2"),
        *("eval_episodes=2", "env.envs_per_seed=2", "env.steps_per_env=100", "algorithm.minibatch_size=100"),
        *("algorithm.epochs=2", "env.max_episode_steps=100", "figure=false", "progress=false"),
    )
    straight = tmp_path / "straight"
    safe_control_experiment(compose_recipe("safe_control", *args), straight)
    killed = tmp_path / "killed"
    kill_after_rows("safe_control", args, killed, rows=3 * 2, cwd=tmp_path)
    assert len(_rows(killed / "metrics.csv")) < 3 * 4
    safe_control_experiment(compose_recipe("safe_control", *args), killed)  # resume=true is the default
    assert _without_time(_rows(killed / "metrics.csv")) == _without_time(_rows(straight / "metrics.csv"))
    assert (killed / "eval.csv").read_bytes() == (straight / "eval.csv").read_bytes()
    for name in ("policy.pt", "best_policy.pt"):
        a, b = (torch.load(d / name, weights_only=True)["state"]["actor"] for d in (killed, straight))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize(
    "override,message",
    [
        ("algorithm=foo", "Could not find 'algorithm/foo'"),
        ("algorithm.dual.rule=bar", "algorithm.dual.rule must be one of ['gradient', 'cocob', 'pid', 'optimizer'"),
        ("algorithm=ppo_pid algorithm.dual.k_p=-1", "algorithm.dual.k_p must be a finite number >= 0, got -1"),
        ("env.budgets=[nan,1]", "env.budgets must be a non-empty list, each a finite number >= 0, got [nan, 1]"),
        ("env.budgets=[1]", "env.budgets must be 2 value(s) >= 0"),
        ("algorithm.minibatch_size=30", "minibatch_size (30) must divide the samples per problem"),
        ("seeds=[1,1]", "seeds must be distinct"),
        ("iterations=abc", "iterations must be an integer >= 1, got 'abc'"),
        ("env.envs_per_seed=0", "env.envs_per_seed must be an integer >= 1, got 0"),
        ("env.steps_per_env=-5", "env.steps_per_env must be an integer >= 1, got -5"),
    ],
)
def test_bad_input_is_refused_naming_the_parameter_before_any_work(tmp_path, override, message):
    with pytest.raises((ConfigError, HydraException), match=re.escape(message)):
        cfg = compose_recipe("safe_control", *SMALL, "iterations=1", *override.split())
        safe_control_experiment(cfg, tmp_path / "r")
    assert not (tmp_path / "r" / "metrics.csv").exists()


def test_the_app_prints_bad_input_as_one_line_without_a_traceback(tmp_path):
    proc = run_recipe(
        "safe_control", *SMALL, "iterations=1", "algorithm.dual.rule=bar", f"hydra.run.dir={tmp_path}/r", cwd=tmp_path
    )
    assert proc.returncode != 0 and "algorithm.dual.rule must be one of" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "r" / "metrics.csv").exists()


def test_a_diverging_run_stops_with_its_iterations_written(tmp_path):
    out = tmp_path / "run"
    # λ_1 ≈ 1e38 · (Ĉ − d) overflows float32 in the Lagrangian advantage of iteration 1 (λ_0 = 0 at iteration 0)
    overflow = (
        "algorithm.multiplier_timing=current",
        "algorithm.dual.lr=1e38",
        "algorithm.max_multiplier=inf",
        "algorithm.lagrangian.standardize=false",
    )
    proc = run_recipe("safe_control", *SMALL, "iterations=5", *overflow, f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode != 0 and "every seed diverged" in proc.stderr and "Traceback" not in proc.stderr
    rows = _rows(out / "metrics.csv")
    for seed in ("1", "2"):  # each seed's rows run from iteration 0 to the one before it diverged
        iterations = [int(r["iteration"]) for r in rows if r["seed"] == seed]
        assert iterations == list(range(len(iterations))) and 1 <= len(iterations) < 5


def test_actor_for_another_action_space_is_rejected():
    from torchrl.data import Categorical

    from torchrl_cmdp.envs.safe import make_cartpole
    from torchrl_cmdp.modules.networks import make_actor
    from torchrl_cmdp.trainers.on_policy import _check_action_spec

    env = make_cartpole(problems=2, envs_per_seed=3, **CARTPOLE)
    _check_action_spec(make_actor(4, env.action_spec, seeds=[1, 2], **NET), env)
    with pytest.raises(ValueError, match="does not match the env's action_spec"):
        _check_action_spec(make_actor(4, Categorical(3, shape=(2, 3)), seeds=[1, 2], **NET), env)


def test_device_option_puts_the_networks_and_buffer_on_it(tmp_path):
    proc = run_recipe("safe_control", *SMALL, "iterations=1", "device=cpu", f"hydra.run.dir={tmp_path}/r", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="device"):
            safe_control_experiment(compose_recipe("safe_control", *SMALL, "iterations=1", "device=cuda"), tmp_path)


@pytest.mark.parametrize("preset,iterations", [("smdpo", 16), ("ppo_lag", 26)])
def test_shortened_defaults_reach_the_level_within_budgets(tmp_path, preset, iterations):
    """The recipe's defaults on seed 1, shortened: discounted return ≥ 80 (max 86.6), costs in budget, over the last
    three iterations (seed 1 is at 86.6 from iteration 15 on with the tuned sMDPO,
    benchmarks/results/cartpole_runs/smdpo_tuned, and from 24 on with PPO-Lag)."""
    out = tmp_path / "run"
    overrides = (f"algorithm={preset}", "seeds=[1]", f"iterations={iterations}", "figure=false", "progress=false")
    safe_control_experiment(compose_recipe("safe_control", *overrides), out)
    tail = [r for r in _rows(out / "metrics.csv") if int(r["iteration"]) >= iterations - 3]
    mean = {k: sum(float(r[k]) for r in tail) / len(tail) for k in ("return", "episode_cost_0", "episode_cost_1")}
    assert mean["return"] >= 80.0, mean
    assert mean["episode_cost_0"] <= 7.6 and mean["episode_cost_1"] <= 6.6, mean


def collected_log_probs_match_the_local_actor(kind, ray_address=None):
    """Train two iterations with the ``kind`` collector, then check that a freshly collected batch was sampled by
    the trainer's current weights: the workers' ``action_log_prob`` equals the local actor's log-probability."""
    import functools

    from tests.conftest import compose_recipe
    from torchrl_cmdp.envs.safe import make_cartpole
    from torchrl_cmdp.estimators.advantages import ConstrainedGAE
    from torchrl_cmdp.estimators.on_policy import GAEEpisodeEstimator
    from torchrl_cmdp.modules import LagrangeMultiplier, LagrangianAdvantage, ProjectedGradientDescent
    from torchrl_cmdp.modules.networks import make_actor, make_critic
    from torchrl_cmdp.objectives import ConstrainedCriticLoss, SMDPOLoss
    from torchrl_cmdp.optim import PerSeedStep
    from torchrl_cmdp.trainers.collectors import make_collector
    from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDual
    from torchrl_cmdp.updates.epochs import LossEpochs

    assert compose_recipe("safe_control", f"collector.kind={kind}")["collector"]["kind"] == kind
    seeds = [1, 2]
    env = make_cartpole(problems=2, envs_per_seed=4, **CARTPOLE)
    maker = functools.partial(make_cartpole, problems=2, envs_per_seed=2, **CARTPOLE)
    actor = make_actor(4, env.action_spec, seeds=seeds, **{**NET, "num_cells": [16]})
    critic, cost_critic = (
        make_critic(4, 1, "state_value", seeds=seeds, **CRITIC),
        make_critic(4, 2, "cost_value", seeds=seeds, **CRITIC),
    )
    constraints = env.transform[0].constraints
    multiplier = LagrangeMultiplier(
        constraints, ProjectedGradientDescent(0.05), 100.0, batch_shape=(2,), initial_multiplier=0.0
    )
    loss = SMDPOLoss(actor, eta=0.3, reduction="none")
    loss.set_keys(advantage="lagrangian_advantage")
    critic_loss = ConstrainedCriticLoss(critic, cost_critic, reduction="none")
    gae = ConstrainedGAE(critic, cost_critic)
    primal = LossEpochs(
        actor,
        loss,
        critic_loss,
        LagrangianAdvantage(constraints),
        PerSeedStep(torch.optim.Adam(actor.parameters(), lr=1e-2)),
        PerSeedStep(torch.optim.Adam(critic_loss.parameters(), lr=1e-3)),
        samples_per_problem=4 * 25,
        epochs=2,
        minibatch_size=50,
    )
    collector = make_collector(
        kind, maker, actor, frames_per_batch=2 * 4 * 25, workers=2, env_dim=1, ray_address=ray_address
    )
    trainer = OnPolicyPrimalDual(
        env, collector, actor, GAEEpisodeEstimator(gae, (2,), 2), multiplier, primal, seeds=seeds,
        reseed=True, device="cpu",
    )  # fmt: skip
    try:
        first = [p.detach().clone() for p in actor.parameters()]
        for iteration in range(2):  # the stages of an iteration (the dual step aside)
            trainer.seed_iteration(iteration)
            data = trainer.collect()
            trainer.primal_step(iteration, data, trainer.estimate(iteration, data))
        assert any(not torch.equal(a, p) for a, p in zip(first, actor.parameters(), strict=True))  # it learnt
        data = trainer.collect()  # [P, N, T]
        assert data.shape == (2, 4, 25)
        with torch.no_grad():
            log_prob = actor.get_dist(data.select("observation").clone()).log_prob(data["action"])
        assert torch.allclose(log_prob.reshape(-1), data["action_log_prob"].reshape(-1), atol=1e-5)
    finally:
        trainer.shutdown()


def test_multi_process_collector_workers_act_with_the_trainers_current_weights():
    collected_log_probs_match_the_local_actor("multi")
