"""The off-policy recipe end to end: each dual rule's step by hand, exact resume with the replay buffer after
SIGKILL, bad input (docs/off_policy.md)."""

import csv

import pytest
import torch
from off_policy import experiment as off_policy_experiment

from reproduction.runs import ConfigError
from tests.conftest import compose_recipe, kill_after_rows
from torchrl_cmdp.deploy import export_policy, load_env, load_policy
from torchrl_cmdp.io.checkpoint import TIMING_COLUMNS

pytestmark = pytest.mark.slow  # end-to-end recipe runs

#: 2 seeds × 1 env × 50 steps per iteration, the first iteration uniform (no updates); no episode of HalfCheetah's
#: 1000 steps ends, so the dual step reads Ĉ = 0 against the budget of 25: a slack of 25
SMALL = (
    "seeds=[1,2]", "env.steps_per_env=50", "algorithm.init_random_frames=50", "algorithm.batch_size=16",
    "network.num_cells=[16,16]", "algorithm.initial_multiplier=0.5", "figure=false", "progress=false",
)  # fmt: skip


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(
    "overrides,expected",
    [
        # Adam (lr 1e-3) after each of the 50 updates on one gradient: m̂ / √v̂ = 1, so λ = 0.5 − 50 · 1e-3
        (("sac=sac_lag",), 0.45),
        (("sac=sac_lag", "algorithm.dual_steps=per_iteration"), 0.499),
        # PID: I = 0.5 + 0.01 · (−25) = 0.25, P = 0.05 · (−25), D = 0: λ = 0.1 · (−1.25) + 0.25
        (("sac=sac_lag_pid",), 0.125),
        # COCOB, α 5: L = G = 25, θ = −25, β = −25 / (25 · max(50, 125)), λ = 0.5 + β · 25
        (("sac=sac_lag_cocob",), 0.3),
    ],
)
def test_each_dual_rule_steps_lambda_as_by_hand(tmp_path, overrides, expected):
    out = tmp_path / "run"
    off_policy_experiment(compose_recipe("off_policy", *SMALL, "iterations=3", "eval_every=0", *overrides), out)
    rows = _rows(out / "metrics.csv")
    lam = {(int(r["iteration"]), int(r["seed"])): float(r["lam_0"]) for r in rows}
    for seed in (1, 2):
        assert lam[0, seed] == lam[1, seed] == 0.5  # the warm-up iteration neither updates nor steps λ
        assert lam[2, seed] == pytest.approx(expected, abs=1e-6)
    trained = [r for r in rows if r["iteration"] != "0"]
    assert all(float(r["loss_qvalue"]) >= 0 and r["loss_actor"] != "" for r in trained)
    assert {"policy.pt", "complete.json"} <= {p.name for p in out.iterdir()}


def test_the_auto_alpha_preset_learns_each_seeds_temperature_beside_sac_lags_dual(tmp_path):
    out = tmp_path / "run"
    off_policy_experiment(
        compose_recipe("off_policy", *SMALL, "iterations=3", "eval_every=0", "sac=sac_lag_auto_alpha"), out
    )
    rows = _rows(out / "metrics.csv")
    by = {(int(r["iteration"]), int(r["seed"])): r for r in rows}
    for seed in (1, 2):
        assert float(by[2, seed]["lam_0"]) == pytest.approx(0.45, abs=1e-6)  # sac_lag's dual, as by hand above
        # log α starts at log 0.2 and takes Adam steps (lr 3e-4) of size ≈ lr: after 50 updates α ≠ 0.2, within 2 %
        alpha = float(by[1, seed]["alpha"])
        assert alpha != pytest.approx(0.2, abs=1e-6) and alpha == pytest.approx(0.2, rel=0.02)
    assert by[1, 1]["alpha"] != by[1, 2]["alpha"]  # each seed its own temperature


def test_the_q_cost_signal_steps_on_the_critics_estimate(tmp_path):
    out = tmp_path / "run"
    args = (
        *SMALL,
        "iterations=3",
        "eval_every=0",
        "algorithm.dual_signal=q_cost",
        "algorithm.dual_steps=per_iteration",
    )
    off_policy_experiment(compose_recipe("off_policy", *args), out)
    rows = [r for r in _rows(out / "metrics.csv") if r["iteration"] == "2"]
    # Q_c of a barely trained critic is far below the budget in episode units: one Adam step down
    assert all(abs(float(r["cost_action_value_0"])) < 1.0 for r in rows)
    assert all(float(r["lam_0"]) == pytest.approx(0.499, abs=1e-6) for r in rows)


def test_a_killed_run_resumes_with_its_replay_buffer_to_the_same_rows_and_policies(tmp_path):
    # 100-step episodes: training episodes end across the kill, and each evaluation is 2 × 100 steps, not 2 × 1000
    args = (*SMALL, "iterations=6", "checkpoint_every=1", "eval_every=2", "eval_episodes=2")
    args = (*args, "env.max_episode_steps=100")
    straight = tmp_path / "straight"
    off_policy_experiment(compose_recipe("off_policy", *args), straight)
    killed = tmp_path / "killed"
    kill_after_rows("off_policy", args, killed, rows=2 * 2, cwd=tmp_path)
    assert len(_rows(killed / "metrics.csv")) < 2 * 6
    off_policy_experiment(compose_recipe("off_policy", *args), killed)  # resume=true is the default
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]  # noqa: E731
    assert strip(_rows(killed / "metrics.csv")) == strip(_rows(straight / "metrics.csv"))
    assert (killed / "eval.csv").read_bytes() == (straight / "eval.csv").read_bytes()
    for name in ("policy.pt", "best_policy.pt"):
        a, b = (torch.load(d / name, weights_only=True)["state"]["actor"] for d in (killed, straight))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # the run's policy is taken away as an on-policy run's is: loaded, rolled out, exported
    policy, env = load_policy(straight, seed=1), load_env(straight, seed=1, envs_per_seed=2)
    rollout = env.rollout(5, policy)
    program = torch.export.load(export_policy(straight, seed=1)).module()
    assert torch.allclose(program(rollout["observation"][:, 0]), rollout["action"][:, 0], atol=1e-5)


def test_a_buffer_kept_as_blocks_resumes_to_the_same_rows(tmp_path, monkeypatch):
    """Blocks of 2 KiB, from 2 KiB on: the buffer's tensors live in ``checkpoint.blocks/``; a run that fails after its
    third checkpoint resumes from them to the uninterrupted run's rows (docs/off_policy.md §resume)."""
    from torchrl_cmdp.io import checkpoint as module

    args = (*SMALL, "iterations=5", "checkpoint_every=1", "eval_every=0")
    straight = tmp_path / "straight"
    off_policy_experiment(compose_recipe("off_policy", *args), straight)
    monkeypatch.setattr(module, "BLOCK_BYTES", 2048)
    monkeypatch.setattr(module, "LARGE_BYTES", 2048)
    after = module.Checkpoints.after

    def fail_after_the_third(self, iterations_done, *rest, **kwargs):
        saved = after(self, iterations_done, *rest, **kwargs)
        if iterations_done == 3:
            raise KeyboardInterrupt  # as a kill between two iterations
        return saved

    killed = tmp_path / "killed"
    with monkeypatch.context() as patch:
        patch.setattr(module.Checkpoints, "after", fail_after_the_third)
        with pytest.raises(KeyboardInterrupt):
            off_policy_experiment(compose_recipe("off_policy", *args), killed)
    elements = torch.load(killed / "checkpoint.pt", weights_only=True)["trainer"]["primal_update"]["replay"]
    observations = elements["elements"]["__tensordict__"]["observation"]  # 3 · 50 steps of 2 seeds: [150, 2, 17]
    assert observations["shape"] == [150, 2, 17] and len(observations["__blocks__"]) == 10  # 15 rows of 136 bytes
    off_policy_experiment(compose_recipe("off_policy", *args), killed)
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]  # noqa: E731
    assert strip(_rows(killed / "metrics.csv")) == strip(_rows(straight / "metrics.csv"))
    assert not (killed / "checkpoint.blocks").exists() and not (killed / "checkpoint.pt").exists()


@pytest.mark.parametrize(
    "override,message",
    [
        ("algorithm.tau=-0.1", "algorithm.tau must be"),
        ("algorithm.utd_ratio=0", "algorithm.utd_ratio must be"),
        ("algorithm.buffer_size=8", "algorithm.batch_size (16) must be at most algorithm.buffer_size (8)"),
        ("algorithm.dual_signal=foo", "algorithm.dual_signal must be one of"),
        ("env=cartpole", "off_policy needs an env of batch [seeds, envs] with continuous (Bounded) actions"),
    ],
)
def test_bad_input_is_one_line_naming_it(tmp_path, override, message):
    with pytest.raises(ConfigError) as error:
        off_policy_experiment(compose_recipe("off_policy", *SMALL, "iterations=1", override), tmp_path / "run")
    assert message in str(error.value) and "\n" not in str(error.value)
