"""Bring your own constrained env: a cost the env reports in ``info`` (or as TorchRL's Safety-Gymnasium ``cost``),
any gymnasium id from the command line, a maker of one's own."""

import csv
import functools

import gymnasium as gym
import numpy as np
import pytest
import torch
from safe_control import experiment as safe_control_experiment
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import Composite, Unbounded
from torchrl.envs import BatchSizeTransform, GymWrapper, TransformedEnv
from torchrl.envs.libs.gym import default_info_dict_reader
from torchrl.envs.libs.safety_gymnasium import SafetyGymnasiumWrapper
from torchrl.envs.utils import check_env_specs

from tests.byo_env import CostlyWalk, SixTupleEnv
from tests.conftest import compose_recipe, run_recipe
from torchrl_cmdp.envs.gym import GymVectorEnv, make_gym_cmdp
from torchrl_cmdp.io.checkpoint import TIMING_COLUMNS
from torchrl_cmdp.transforms import ConstraintTransform, ControlEffort, InfoCost


def _walk_cost(observation: torch.Tensor) -> torch.Tensor:
    """What CostlyWalk reports: 1 while |x| > 0.5 (x is the observation's first entry)."""
    return (observation[..., 0].double().abs() > 0.5).double()


def test_info_cost_equals_the_env_info_step_by_step_over_resets():
    env = make_gym_cmdp(
        "tests.byo_env:CostlyWalk-v0",
        [InfoCost("info_cost", 5.0)],
        envs=3,
        info_keys=["cost"],
        normalize_observations=False,
    )
    check_env_specs(env)
    env.set_seed(0)
    torch.manual_seed(0)
    rollout = env.rollout(50, break_when_any_done=False)  # 20-step episodes: two resets on the way
    nxt = rollout["next"]
    assert nxt["done"].sum() == 3 * 2
    assert nxt["info_cost"].dtype == torch.float64 and nxt["cost"].shape == (3, 50, 1)
    expected = _walk_cost(nxt["observation"])
    assert torch.equal(nxt["info_cost"], expected)  # int and float info values alike
    assert torch.equal(nxt["cost"][..., 0].double(), expected)
    assert 0 < expected.mean() < 1
    assert env.transform[0].constraints.thresholds().tolist() == [5.0]


def test_an_env_entry_named_like_the_cost_key_is_a_named_error():
    base = GymWrapper(gym.vector.SyncVectorEnv([CostlyWalk] * 2, autoreset_mode=gym.vector.AutoresetMode.DISABLED))
    spec = Composite({"cost": Unbounded(shape=base.batch_size, dtype=torch.float64)}, shape=base.batch_size)
    base.set_info_dict_reader(default_info_dict_reader(["cost"], spec=spec))  # TorchRL's reader: info["cost"] → cost
    with pytest.raises(ValueError, match=r"the env already has an entry 'cost' \(full_observation_spec"):
        TransformedEnv(base, ConstraintTransform([InfoCost("info_cost", 1.0)])).output_spec  # noqa: B018


def test_safety_gymnasium_layout_cost_is_taken_over():
    # TorchRL's SafetyGymnasiumWrapper on a 6-tuple env (safety-gymnasium itself pins gymnasium 0.28 and cannot be
    # installed beside 1.4): its top-level float64 ``cost`` is read by InfoCost("cost") and replaced by cost[..., 1]
    env = TransformedEnv(SafetyGymnasiumWrapper(SixTupleEnv()), ConstraintTransform([InfoCost("cost", 5.0)]))
    check_env_specs(env)
    assert "cost" not in env.observation_spec.keys() and env.reward_spec["cost"].shape == (1,)
    env.set_seed(2)
    torch.manual_seed(2)
    rollout = env.rollout(60, break_when_any_done=False)  # over two resets
    assert "cost" not in rollout.keys()  # no reset-time cost at the root
    expected = _walk_cost(rollout["next", "observation"])
    assert torch.equal(rollout["next", "cost"][..., 0].double(), expected) and 0 < expected.mean() < 1


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_a_user_maker_trains_from_the_command_line(tmp_path):
    out = tmp_path / "run"
    proc = run_recipe(
        "safe_control", "env._target_=tests.byo_env.make_env", "env.envs_per_seed=2", "env.steps_per_env=20",
        "env.budgets=[5.0]", "seeds=[1]", "iterations=2", "algorithm.minibatch_size=20", "figure=false",
        f"hydra.run.dir={out}", cwd=tmp_path, importable=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    rows = _rows(out / "metrics.csv")
    assert [r["iteration"] for r in rows] == ["0", "1"] and rows[-1]["frames"] == "80"


@pytest.mark.slow
def test_a_module_colon_id_runs_with_its_info_cost(tmp_path):
    out = tmp_path / "run"
    proc = run_recipe(
        "safe_control", "env=gym", "env.id=tests.byo_env:CostlyWalk-v0", "env.cost=info:cost", "env.budgets=[5]",
        "env.envs_per_seed=2", "env.steps_per_env=20", "env.normalize_observations=false", "seeds=[1]",
        "iterations=2", "algorithm.minibatch_size=20", "figure=false", f"hydra.run.dir={out}",
        cwd=tmp_path, importable=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    rows = _rows(out / "metrics.csv")
    assert len(rows) == 2 and float(rows[0]["episodes"]) == 2  # one 20-step episode per env
    assert 0 <= float(rows[0]["episode_cost_0"]) <= 20


def test_bad_gym_settings_name_their_parameter():
    with pytest.raises(ValueError, match="env.id 'NoSuchEnv-v9' is not a registered gymnasium id"):
        make_gym_cmdp("NoSuchEnv-v9", [InfoCost("info_cost", 1.0)], envs=1, normalize_observations=False)
    from torchrl_cmdp.envs.safe import make_gym

    with pytest.raises(ValueError, match="env.cost must be 'velocity' or 'info:<key>'"):
        make_gym(problems=None, id="CartPole-v1", cost="speed", envs_per_seed=1, budgets=[1.0],
                 normalize_observations=False)  # fmt: skip
    with pytest.raises(ValueError, match="env.id 'NoSuchEnv-v9' is not a registered gymnasium id"):
        make_gym(problems=None, id="NoSuchEnv-v9", cost="velocity", envs_per_seed=1, budgets=[1.0],
                 normalize_observations=False)  # fmt: skip  # the id is checked before its cost
    with pytest.raises(ValueError, match="needs env.v_max"):
        make_gym(problems=None, id="CartPole-v1", cost="velocity", envs_per_seed=1, budgets=[1.0],
                 normalize_observations=False)  # fmt: skip


@pytest.mark.slow
def test_a_velocity_task_is_the_gym_maker_with_the_velocity_cost(tmp_path):
    common = ["seeds=[1]", "iterations=2", "env.envs_per_seed=1", "env.steps_per_env=50",
              "algorithm.minibatch_size=50", "algorithm.epochs=1", "figure=false"]  # fmt: skip
    rows = {}
    for name, env in (("task", ["env=halfcheetah_velocity"]), ("gym", ["env=gym", "env.id=HalfCheetah-v4"])):
        out = tmp_path / name
        safe_control_experiment(compose_recipe("safe_control", *env, "env.cost=velocity", *common), out)
        rows[name] = [
            {k: v for k, v in r.items() if k not in ("env", *TIMING_COLUMNS)} for r in _rows(out / "metrics.csv")
        ]
    assert rows["task"] == rows["gym"] and len(rows["gym"]) == 2


class _Countdown(gym.Env):
    """x moves by the action; reward x; terminated after ``length`` steps (each copy of a vector env its own)."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, length: int) -> None:
        self.length = length

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.uniform(-1, 1)), 0
        return np.array([self.x, 0.0]), {}

    def step(self, action):
        self.x += 0.3 * float(action[0])
        self.t += 1
        return np.array([self.x, float(self.t)]), self.x, self.t >= self.length, False, {}


def _countdowns(lengths) -> gym.vector.SyncVectorEnv:
    """A vector env of ``_Countdown`` copies, one per length, autoreset off (as ``make_gym_cmdp`` builds it)."""
    copies = [functools.partial(_Countdown, n) for n in lengths]
    return gym.vector.SyncVectorEnv(copies, autoreset_mode=gym.vector.AutoresetMode.DISABLED)


def test_a_problem_batch_is_the_flat_vector_env_unflattened():
    """``GymVectorEnv(problems=2)`` over 6 copies is the flat wrapper's ``[6]`` batch as ``[2, 3]``, step for step,
    through resets of some copies only (episodes of 2 to 7 steps) and actions that depend on the observation."""

    lengths = (2, 3, 5, 4, 6, 7)
    flat, batched = GymVectorEnv(_countdowns(lengths)), GymVectorEnv(_countdowns(lengths), problems=2)
    assert batched.batch_size == (2, 3) and batched.action_spec.shape == (2, 3, 1)
    assert batched.full_done_spec["done"].shape == (2, 3, 1)
    check_env_specs(batched)
    policy = TensorDictModule(lambda obs: (0.5 - obs[..., :1]).clamp(-1, 1).float(), ["observation"], ["action"])
    batches = []
    for env in (flat, batched):
        env.set_seed(3)
        collector = Collector(
            env, policy, frames_per_batch=6 * 20, total_frames=-1, auto_register_policy_transforms=False
        )
        batches.append(collector.next())
        collector.shutdown()
    flat_batch, batch = batches
    assert batch.shape == (2, 3, 20)
    assert flat_batch["next", "done"].sum() == sum(20 // n for n in lengths)  # copy i ends every lengths[i] steps
    keys = [
        "observation",
        "action",
        ("next", "observation"),
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
    ]
    for key in keys:
        assert torch.equal(batch[key], flat_batch[key].reshape(2, 3, *flat_batch[key].shape[1:])), key


def test_problems_that_do_not_divide_the_vector_env_are_a_named_error():
    vector = gym.vector.SyncVectorEnv([CostlyWalk] * 6, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="4 problems do not divide the vector env's 6 envs"):
        GymVectorEnv(vector, problems=4)


def test_the_effort_cost_reads_the_root_action_after_a_users_own_batch_size_transform():
    """A user's ``BatchSizeTransform`` in front of the constraint transform leaves the root step data in the flat
    batch; the effort cost, which reads the root ``action``, is that of the batch the wrapper declares."""
    effort = [ControlEffort(0.04, 10.0)]  # c = 1[‖a‖² > 0.04]
    unflatten = BatchSizeTransform(reshape_fn=lambda td: td.unflatten(0, (2, 2)))
    users = TransformedEnv(GymVectorEnv(_countdowns([5] * 4)), unflatten)
    users.append_transform(ConstraintTransform(effort))
    declared = TransformedEnv(GymVectorEnv(_countdowns([5] * 4), problems=2), ConstraintTransform(effort))
    action = torch.tensor([[[0.1], [0.3]], [[-0.25], [0.0]]])
    costs = [env.step(env.reset().set("action", action))["next", "cost"] for env in (users, declared)]
    assert costs[0].shape == costs[1].shape == (2, 2, 1)
    assert costs[0].squeeze(-1).tolist() == costs[1].squeeze(-1).tolist() == [[0.0, 1.0], [1.0, 0.0]]
