"""A trained policy taken away: policy files, load_policy/load_env, evaluation (and the best feasible policy), the
export that plain torch runs, videos and the bad inputs (docs/conventions.md §policy files, §evaluation, §export)."""

import csv
import math

import pytest
import torch
from evaluate import experiment as evaluate_experiment
from safe_control import experiment as safe_control_experiment
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, OneHot
from torchrl.envs.utils import ExplorationType, set_exploration_type

from reproduction.runs import ConfigError
from tests.conftest import compose_recipe, run_python
from tests.recipes.test_safe_control import SMALL as RECIPE_SMALL
from torchrl_cmdp.constraints import Constraint, ConstraintSet
from torchrl_cmdp.deploy import (
    BestFeasiblePolicy,
    deterministic_actions,
    evaluation_seed,
    export_policy,
    load_env,
    load_policy,
    policy_record,
)
from torchrl_cmdp.io.policy import PolicyFileError, read_policy, save_policy
from torchrl_cmdp.modules.networks import make_actor
from torchrl_cmdp.transforms import RunningObservationNorm

#: the recipe tests' small CartPole run (2 seeds × 4 envs × 50 steps), evaluated after iterations 2 and 3
SMALL = (*RECIPE_SMALL, "iterations=3", "eval_every=2", "eval_episodes=3")


@pytest.fixture(scope="module")
def cartpole_run(tmp_path_factory):
    """A 3-iteration CartPole run of two seeds, evaluated after iterations 2 and 3."""
    out = tmp_path_factory.mktemp("run")
    safe_control_experiment(compose_recipe("safe_control", *SMALL), out)
    return out


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_run_directory_holds_its_policy_in_one_format(cartpole_run):
    record = torch.load(cartpole_run / "policy.pt", weights_only=True)
    assert record["format"] == "torchrl_cmdp.policy" and record["version"] == 1 and record["kind"] == "neural"
    assert record["seeds"] == [1, 2] and record["iteration"] == 3
    assert record["config"]["env"]["name"] == "cartpole" and record["config"]["network"]["num_cells"] == [64, 64]
    weights = [v for k, v in record["state"]["actor"].items() if k.endswith("weight")]
    assert weights[0].shape == (2, 4, 64)  # one stacked network per seed
    best = torch.load(cartpole_run / "best_policy.pt", weights_only=True)
    assert len(best["iteration"]) == 2 and set(best["iteration"]) <= {2, 3}


def test_load_policy_rolls_out_on_the_rebuilt_env_and_a_seed_alone_acts_as_in_the_batch(cartpole_run):
    one, both = load_policy(cartpole_run, seed=2), load_policy(cartpole_run)
    env = load_env(cartpole_run, seed=2, envs_per_seed=5)
    assert tuple(env.batch_size) == (5,) and tuple(load_env(cartpole_run).batch_size) == (2, 1)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(20, one)
    assert rollout.shape[0] == 5 and "cost" in rollout["next"].keys()
    observations = torch.randn(30, 4)
    alone = deterministic_actions(one, observations)
    stacked = deterministic_actions(both, observations.expand(2, 30, 4))
    assert torch.equal(alone, stacked[1])


def test_training_evaluation_rows_and_the_evaluate_recipe_gives_the_same_file_twice(cartpole_run):
    training = [r for r in rows(cartpole_run / "eval.csv") if r["policy"] == "training"]
    assert len(training) == 2 * 3 * 2  # seeds × episodes × evaluations (after iterations 2 and 3)
    assert {r["iteration"] for r in training} == {"2", "3"}
    cfg = compose_recipe("evaluate", f"run_dir={cartpole_run}", "episodes=4")
    evaluate_experiment(cfg, cartpole_run)
    first = (cartpole_run / "eval.csv").read_bytes()
    evaluate_experiment(cfg, cartpole_run)
    assert (cartpole_run / "eval.csv").read_bytes() == first
    written = rows(cartpole_run / "eval.csv")
    final = [r for r in written if r["policy"] == "policy"]
    assert len(final) == 8 and [r for r in written if r["policy"] == "training"] == training  # kept
    # the final policy's deterministic episodes are the training evaluation's at iteration 3 (same streams)
    at_3 = [r for r in training if r["iteration"] == "3"]
    assert [r["episode_return"] for r in final if int(r["episode"]) < 3] == [r["episode_return"] for r in at_3]


def test_evaluate_refuses_bad_input_in_one_line_and_writes_nothing(cartpole_run, tmp_path):
    before = {p.name: p.read_bytes() for p in cartpole_run.iterdir() if p.is_file()}
    cases = {
        "episodes=0": "episodes must be an integer >= 1, got 0",
        "exploration=greedy": "exploration must be one of ['deterministic', 'random'], got 'greedy'",
        "seeds=[7]": r"seed(s) [7] not in this run: its seeds are [1, 2]",
        "+env_overrides.max_episode_steps=-3": "max_episode_steps must be an integer >= 1, got -3",
        "policies=[latest]": "policy must be 'policy' or 'best_policy', got 'latest'",
    }
    for override, message in cases.items():
        with pytest.raises(ConfigError) as error:
            evaluate_experiment(compose_recipe("evaluate", f"run_dir={cartpole_run}", override), cartpole_run)
        assert message in str(error.value) and "\n" not in str(error.value)
    assert {p.name: p.read_bytes() for p in cartpole_run.iterdir() if p.is_file()} == before
    with pytest.raises(ConfigError, match=r"policy.pt does not exist .*saved no policy"):
        evaluate_experiment(compose_recipe("evaluate", f"run_dir={tmp_path}"), tmp_path)
    torch.save({"actor": {}}, tmp_path / "policy.pt")  # an older run's bare parameters
    with pytest.raises(ConfigError, match=r"is not a torchrl_cmdp policy file"):
        evaluate_experiment(compose_recipe("evaluate", f"run_dir={tmp_path}"), tmp_path)


def test_an_env_of_another_observation_size_is_named(cartpole_run, tmp_path):
    record = read_policy(cartpole_run / "policy.pt")
    record["config"]["observation_dim"] = 5
    save_policy(tmp_path / "policy.pt", **{k: record[k] for k in ("kind", "seeds", "state", "config", "iteration")})
    with pytest.raises(ValueError, match=r"the env's observation size 4 differs from the policy's 5"):
        load_env(tmp_path)


def test_the_evaluation_stream_is_not_a_training_one():
    assert evaluation_seed(1) == hash((1, -1)) % (2**31 - 1)
    training = {hash((s, t)) % (2**31 - 1) for s in range(1, 6) for t in range(200)}
    assert not training & {evaluation_seed(s) for s in range(1, 6)}


def test_the_best_feasible_policy_follows_fsrl_rule_seed_by_seed(tmp_path):
    constraints = ConstraintSet([Constraint(25.0, "cost", "velocity")])
    best = BestFeasiblePolicy(tmp_path / "best_policy.pt", constraints, 2)
    # per seed (return, cost) at iterations 1..5; seed 1: infeasible, less infeasible, feasible, feasible lower,
    # then infeasible higher; seed 2: never feasible (the least violation wins)
    history = {
        1: [(100.0, 35.0), (50.0, 30.0), (80.0, 20.0), (70.0, 10.0), (500.0, 26.0)],
        2: [(10.0, 40.0), (20.0, 30.0), (30.0, 31.0), (5.0, 28.0), (40.0, 29.0)],
    }
    for it in range(5):
        means = TensorDict(
            eval_return=torch.tensor([history[1][it][0], history[2][it][0]], dtype=torch.float64),
            eval_cost=torch.tensor([[history[1][it][1]], [history[2][it][1]]], dtype=torch.float64),
            batch_size=[2],
        )
        weights = torch.full((2, 3), float(it + 1))
        pid_history = torch.zeros(10, 2, 1)  # a dual rule's state is not one entry per seed: not kept
        state = {"actor": {"w": weights}, "observation_norm": None, "multiplier": {"history": pid_history}}
        record = {"kind": "neural", "seeds": [1, 2], "config": {"batched": True}, "state": state}
        best.update(it + 1, means, record)
    assert best.iteration.tolist() == [3, 4] and best.feasible.tolist() == [True, False]
    saved = read_policy(tmp_path / "best_policy.pt")
    assert saved["iteration"] == [3, 4]
    assert torch.equal(saved["state"]["actor"]["w"], torch.tensor([[3.0] * 3, [4.0] * 3]))
    assert "multiplier" not in saved["state"]


def _policy_file(path, spec, distribution, normalized=True):
    """A policy file of an untrained stacked actor of seeds [1, 2] on ``spec`` (3 observations), with fixed
    observation statistics."""
    actor = make_actor(3, spec, num_cells=[8], activation="tanh", distribution=distribution, seeds=[1, 2])
    norm = None
    if normalized:
        norm = RunningObservationNorm(3, problem_shape=(2,))
        norm.loc.copy_(torch.tensor([0.5, -1.0, 2.0]).expand(2, 1, 3) * torch.tensor([1.0, 2.0]).reshape(2, 1, 1))
        norm.scale.copy_(torch.tensor([2.0, 0.5, 1.5]).expand(2, 1, 3))
    network = {"num_cells": [8], "activation": "tanh", "distribution": distribution, "init_std": 1.0}
    state, config = policy_record(
        actor, norm, seeds=[1, 2], batched=True, observation_dim=3, action_spec=spec, network=network,
        env={"name": "none"},
    )  # fmt: skip
    save_policy(path / "policy.pt", kind="neural", seeds=[1, 2], state=state, config=config, iteration=1)


SPECS = {
    "normal": (Bounded(-torch.ones(2, 1, 2), torch.ones(2, 1, 2), shape=(2, 1, 2)), "normal"),
    "tanh_normal": (Bounded(-2 * torch.ones(2, 1, 2), 3 * torch.ones(2, 1, 2), shape=(2, 1, 2)), "tanh_normal"),
    "categorical": (Categorical(3, shape=(2, 1)), "normal"),
    "onehot": (OneHot(3, shape=(2, 1, 3)), "normal"),
}


@pytest.mark.parametrize("kind", list(SPECS))
def test_the_export_runs_under_plain_torch_and_acts_as_load_policy(tmp_path, kind):
    spec, distribution = SPECS[kind]
    _policy_file(tmp_path, spec, distribution, normalized=kind != "onehot")
    path = export_policy(tmp_path, 2)
    assert path == tmp_path / "policy_seed2.pt2"
    observations = torch.randn(100, 3, generator=torch.Generator().manual_seed(0))
    expected = deterministic_actions(load_policy(tmp_path, seed=2), observations)
    torch.save({"observations": observations, "expected": expected}, tmp_path / "check.pt")
    code = f"""
import importlib.abc, sys
class Blocked(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torchrl", "tensordict", "torchrl_cmdp"):
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Blocked())
import torch
check = torch.load(r"{tmp_path / "check.pt"}", weights_only=True)
actions = torch.export.load(r"{path}").module()(check["observations"])
assert not any(m.split(".")[0] in ("torchrl", "tensordict", "torchrl_cmdp") for m in sys.modules), "imported"
assert actions.dtype == check["expected"].dtype, (actions.dtype, check["expected"].dtype)
print(float((actions.double() - check["expected"].double()).abs().max()))
"""
    proc = run_python(code, cwd=tmp_path, fresh=True)  # nothing of torchrl's imported before the code
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout.strip()) <= 1e-6


def test_export_refuses_a_seed_the_run_does_not_have(tmp_path):
    _policy_file(tmp_path, *SPECS["normal"])
    with pytest.raises(ValueError, match=r"seed\(s\) \[3\] not in this run: its seeds are \[1, 2\]"):
        export_policy(tmp_path, 3)
    with pytest.raises(PolicyFileError, match="best_policy.pt does not exist"):
        export_policy(tmp_path, 1, policy="best_policy")


def test_the_observation_normalisation_is_the_policys_first_module(tmp_path):
    _policy_file(tmp_path, *SPECS["normal"])
    policy = load_policy(tmp_path, seed=2)
    scaler = policy[0].module
    x = torch.tensor([[1.0, 1.0, 1.0]])
    expected = (x - torch.tensor([1.0, -2.0, 4.0])) / torch.tensor([2.0, 0.5, 1.5])  # seed 2's statistics
    assert torch.allclose(scaler(x), expected) and not math.isnan(float(scaler(x).sum()))


def test_a_run_whose_dual_rule_keeps_an_optimisers_state_saves_and_loads_its_policy(tmp_path):
    """``dual.rule=optimizer`` (FOCOPS's: Adam on λ) keeps the optimiser's state dict as the rule's extra state —
    tensors inside dicts; the policy file copies it and loads with ``weights_only=True``."""
    safe_control_experiment(compose_recipe("safe_control", *SMALL, "algorithm=focops"), tmp_path)
    record = read_policy(tmp_path / "policy.pt")
    extra = next(v for k, v in record["state"]["multiplier"].items() if k.endswith("_extra_state"))
    assert extra["optimizer"]["state"][0]["step"] > 0  # Adam's state on λ, stepped
    policy = load_policy(tmp_path, seed=2)
    assert policy(TensorDict(observation=torch.zeros(4), batch_size=[]))["action"].shape == ()
