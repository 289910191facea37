"""Velocity-constrained MuJoCo tasks: the cost transform against gymnasium's own info, step by step."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from tests.conftest import compose_recipe
from torchrl_cmdp.envs.gym import VELOCITY_THRESHOLDS
from torchrl_cmdp.envs.safe import VELOCITY_TASKS, make_velocity_task


@pytest.mark.parametrize("task,v_max", [("halfcheetah", 0.05), ("ant", 0.5)])
def test_velocity_cost_equals_gymnasium_info_indicators_step_by_step(task, v_max):
    n, steps, seed = 2, 40, 7  # v_max is low, so that the indicator takes both values along the run
    env = make_velocity_task(
        problems=None,
        task=task,
        envs_per_seed=n,
        v_max=v_max,
        effort_threshold=2.0,
        budgets=[25.0, 10.0],
        normalize_observations=False,
    )
    env.set_seed(seed)  # vector reset with seed (sub-env i gets seed + i), then the env's own reset
    td = env.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, n, env.action_spec.shape[-1]))
    plain = [gym.make(VELOCITY_TASKS[task]) for _ in range(n)]
    for i, p in enumerate(plain):
        p.reset(seed=seed + i)
        first = p.reset()[0]
        assert np.allclose(td["observation"][i].numpy(), first, atol=1e-6)
    mixed, ended = [], False
    for t in range(steps):
        td["action"] = torch.as_tensor(actions[t], dtype=torch.float32)
        td = env.step(td)
        cost = td["next", "cost"].numpy()
        for i, p in enumerate(plain):
            _, _, terminated, _, info = p.step(td["action"][i].numpy())
            assert bool(td["next", "terminated"][i]) == terminated
            ended |= terminated
            planar = VELOCITY_THRESHOLDS[VELOCITY_TASKS[task]][1]
            speed = np.hypot(info["x_velocity"], info["y_velocity"]) if planar else info["x_velocity"]
            assert cost[i, 0] == float(speed > v_max), (t, i, speed)
            assert cost[i, 1] == float((td["action"][i].numpy().astype(np.float64) ** 2).sum() > 2.0)
            mixed.append(cost[i, 0])
        if ended:  # compared up to and including the first termination (the plain envs do not auto-reset)
            break
        td = td["next"].clone()
    assert 0 < np.mean(mixed) < 1
    assert [c.name for c in env.transform[0].constraints] == ["velocity", "effort"]
    assert env.transform[0].constraints.thresholds().tolist() == [25.0, 10.0]


def test_velocity_tasks_carry_the_v1_thresholds():
    assert {k: VELOCITY_THRESHOLDS[v][0] for k, v in VELOCITY_TASKS.items()} == {
        "halfcheetah": 3.2096,
        "hopper": 0.7402,
        "walker2d": 2.3415,
        "ant": 2.6222,
        "humanoid": 1.4149,
        "swimmer": 0.2282,
    }


def test_velocity_task_bad_input():
    hopper = {"envs_per_seed": 1, "budgets": [25.0], "normalize_observations": False}
    with pytest.raises(ValueError, match="unknown velocity task 'cheetah'"):
        make_velocity_task(problems=None, task="cheetah", **hopper)
    with pytest.raises(ValueError, match="budgets must be 1 value"):
        make_velocity_task(problems=None, task="hopper", **{**hopper, "budgets": [-1.0]})
    with pytest.raises(ValueError, match="velocity threshold must be >= 0"):
        make_velocity_task(problems=None, task="hopper", v_max=-0.5, **hopper)
    with pytest.raises(ValueError, match="problems must be an integer"):
        make_velocity_task(problems=0, task="hopper", **hopper)


@pytest.mark.slow
@pytest.mark.parametrize("env_name", ["hopper_velocity", "halfcheetah_velocity_effort"])
def test_safe_control_recipe_runs_a_short_locomotion_job(tmp_path, env_name):
    from safe_control import experiment

    out = tmp_path / "run"
    overrides = (f"env={env_name}", "algorithm=ppo_lag", "seeds=[3]", "iterations=2", "env.envs_per_seed=2",
                 "env.steps_per_env=100", "algorithm.minibatch_size=100", "algorithm.epochs=2",
                 "figure=false")  # fmt: skip
    experiment(compose_recipe("safe_control", *overrides), out)
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert "episode_cost_0" in header and ("episode_cost_1" in header) == env_name.endswith("effort")


def test_cartpole_utility_form_is_one_minus_the_cost_form_step_by_step():
    """``env.sense=utility``: the same episodes (same start states and actions) give ``u = 1 − c`` per step and per
    constraint, with the thresholds declared as utilities; a terminated episode's utility falls short of
    ``b = 200 − d`` (docs/neural.md §envs)."""
    from torchrl_cmdp.envs.safe import constraints_of, make_cartpole

    common = {"problems": 2, "envs_per_seed": 3, "max_episode_steps": 200, "normalize_observations": False}
    cost_env = make_cartpole(budgets=[7.6, 6.6], **common)
    utility_env = make_cartpole(budgets=[192.4, 193.4], sense="utility", **common)
    assert [(c.sense, c.threshold) for c in constraints_of(utility_env)] == [("utility", 192.4), ("utility", 193.4)]
    assert [(c.sense, c.threshold) for c in constraints_of(cost_env)] == [("cost", 7.6), ("cost", 6.6)]
    runs = []
    for env in (cost_env, utility_env):
        env.set_seed(3)
        torch.manual_seed(0)
        runs.append(env.rollout(60, break_when_any_done=False))
    cost, utility = (run["next", "cost"] for run in runs)
    torch.testing.assert_close(runs[0]["action"], runs[1]["action"])
    assert cost.shape == utility.shape == (2, 3, 60, 2)
    assert torch.equal(utility, 1 - cost) and 0 < cost.sum() < cost.numel()
    # random actions end every episode well before 200 steps: its utility is below the threshold
    first_done = runs[1]["next", "done"].squeeze(-1).float().argmax(-1)
    assert (first_done < 60).all() and (utility.sum(-2) < torch.tensor([192.4, 193.4])).all()
    with pytest.raises(ValueError, match="env.sense must be 'cost' or 'utility', got 'reward'"):
        make_cartpole(budgets=[7.6, 6.6], sense="reward", **common)


def test_cartpole_utility_config_declares_the_papers_sense():
    env = compose_recipe("safe_control", "env=cartpole_utility")["env"]
    assert (env["maker"], env["sense"], env["budgets"]) == ("cartpole", "utility", [192.4, 193.4])
    assert compose_recipe("safe_control")["env"]["sense"] == "cost"


def test_an_observation_norm_never_refreshed_warns_once():
    import warnings

    from torchrl.envs import TransformedEnv

    from torchrl_cmdp.envs.cartpole import CartPoleCMDP
    from torchrl_cmdp.transforms import RunningObservationNorm

    norm = RunningObservationNorm(4, warn_after=30)
    env = TransformedEnv(CartPoleCMDP(batch_size=(2,), dtype=torch.float32), norm)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.rollout(80, break_when_any_done=False)
    messages = [str(w.message) for w in caught if "RunningObservationNorm" in str(w.message)]
    assert len(messages) == 1 and "normalised 30 steps without a refresh" in messages[0]
    refreshed = RunningObservationNorm(4, warn_after=30)
    env = TransformedEnv(CartPoleCMDP(batch_size=(2,), dtype=torch.float32), refreshed)
    refreshed.update_(env.rollout(5)["observation"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.rollout(80, break_when_any_done=False)
    assert not [w for w in caught if "RunningObservationNorm" in str(w.message)]
