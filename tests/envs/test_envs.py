import pytest
import torch
from torchrl.envs.utils import check_env_specs

from tests.conftest import random_cmdp
from torchrl_cmdp.envs import GridWorldCMDP, TabularCMDPEnv, gridworld_model
from torchrl_cmdp.envs.gridworld import PAIRED_THRESHOLDS


@pytest.mark.parametrize("batch_size", [(), (4,), (2, 3)])
def test_check_env_specs(batch_size):
    check_env_specs(GridWorldCMDP(batch_size=batch_size, seed=0))
    check_env_specs(GridWorldCMDP(batch_size=batch_size, seed=0, extra_constraints=True, max_episode_steps=2))


def test_cost_entry_is_declared_as_utility():
    env = GridWorldCMDP(batch_size=(3,), seed=0, extra_constraints=True)
    assert env.reward_spec["cost"].shape == (3, 3)
    assert [c.sense for c in env.constraints] == ["utility"] * 3
    assert [c.threshold for c in env.constraints] == [1.5, 0.85, 2.7]


def test_gridworld_model_layout():
    m = gridworld_model(0.9)
    # moves, walls and teleports (docs/reference.md §2)
    nxt = m.P.argmax(-1)
    assert nxt[12].tolist() == [11, 13, 7, 17]
    assert nxt[0].tolist() == [0, 1, 0, 5]
    assert nxt[24].tolist() == [23, 24, 19, 24]
    assert nxt[1].tolist() == [21] * 4 and nxt[3].tolist() == [13] * 4
    assert m.P.max(-1).values.eq(1).all()
    assert m.reward[1].eq(1).all() and m.reward[3].eq(0.5).all() and m.reward.sum() == 6.0
    assert m.cost[3, :, 0].eq(1).all() and m.cost[1, :, 0].eq(0.1).all()
    assert torch.allclose(m.rho, torch.full((25,), 0.04, dtype=torch.float64))


def test_transitions_follow_the_model():
    env = GridWorldCMDP(batch_size=(512,), seed=1)
    td = env.reset()
    for _ in range(5):
        s = td["observation"]
        td["action"] = torch.randint(0, 4, (512,))
        td = env.step(td)
        nxt = td["next", "observation"]
        assert torch.equal(nxt, env.P[s, td["action"]].argmax(-1))
        assert torch.allclose(td["next", "reward"].squeeze(-1).double(), env.r[s, td["action"]])
        assert torch.allclose(td["next", "cost"].double(), env.c[s, td["action"]], atol=1e-7)
        td = td["next"].clone()


def test_stochastic_transitions_match_P_within_a_chi_square_bound():
    from scipy import stats

    model = random_cmdp(0)
    model = model.replace(rho=torch.nn.functional.one_hot(torch.tensor(2), model.n_states).double())
    env = TabularCMDPEnv(model, batch_size=(20000,), seed=3)
    td = env.reset()
    assert td["observation"].eq(2).all()
    td["action"] = torch.ones(20000, dtype=torch.long)
    nxt = env.step(td)["next", "observation"]
    counts = torch.bincount(nxt, minlength=model.n_states).double()
    expected = 20000 * model.P[2, 1]
    chi2 = ((counts - expected) ** 2 / expected).sum().item()
    assert chi2 < stats.chi2.ppf(0.999, model.n_states - 1)


def test_reset_draws_rho_and_seeding_is_reproducible():
    a = GridWorldCMDP(batch_size=(50000,), seed=7).reset()["observation"]
    b = GridWorldCMDP(batch_size=(50000,), seed=7).reset()["observation"]
    assert torch.equal(a, b)
    freq = torch.bincount(a, minlength=25).double() / 50000
    assert (freq - 0.04).abs().max() < 0.005


def test_gamma_setter_picks_the_paired_threshold_and_override_wins():
    env = GridWorldCMDP(gamma=0.9)
    assert env.constraints[0].threshold == 1.5
    for gamma, b in PAIRED_THRESHOLDS.items():
        env.gamma = gamma
        assert env.gamma == gamma and env.model.gamma == gamma
        assert env.constraints[0].threshold == b
    fixed = GridWorldCMDP(gamma=0.9, threshold=1.2)
    fixed.gamma = 0.8
    assert fixed.constraints[0].threshold == 1.2 and fixed.model.gamma == 0.8


@pytest.mark.parametrize("gamma", [0.0, 1.0, -0.5, 1.5])
def test_gamma_outside_unit_interval_is_rejected(gamma):
    with pytest.raises(ValueError, match=r"gamma must be in \(0, 1\)"):
        GridWorldCMDP(gamma=gamma)


def test_unpaired_gamma_needs_a_threshold():
    with pytest.raises(ValueError, match="no paired threshold"):
        gridworld_model(0.95)
    assert gridworld_model(0.95, threshold=1.0).constraints[0].threshold == 1.0


def test_the_cost_is_added_by_a_transform_reading_the_state_the_action_was_taken_in():
    from torchrl_cmdp.transforms.constraints import TabularCost

    env = GridWorldCMDP(batch_size=(4,), seed=0)
    assert "cost" not in env.base_env.full_reward_spec.keys() and "cost" in env.full_reward_spec.keys()
    assert [type(s) for s in env.transform[-1].signals] == [TabularCost]
    td = env.reset()
    td["action"] = torch.tensor([0, 1, 2, 3])
    td["observation"] = torch.tensor([3, 1, 12, 3])  # (s, a) pairs whose c is known: c[3] = 1, c[1] = 0.1
    env.base_env._state = td["observation"].clone()
    out = env.step(td)
    assert out["next", "cost"].squeeze(-1).tolist() == pytest.approx([1.0, 0.1, 0.0, 1.0])
    # offline relabelling of stored transitions reads the same root keys (s', here 13/21, would give 0)
    out["next", "cost"] = torch.zeros(4, 1)
    assert env.transform[-1](out)["next", "cost"].squeeze(-1).tolist() == pytest.approx([1.0, 0.1, 0.0, 1.0])


def test_a_time_limit_is_torchrls_step_counter():
    from torchrl.envs import StepCounter

    env = GridWorldCMDP(batch_size=(2,), seed=0, max_episode_steps=2)
    assert isinstance(env.transform[0], StepCounter) and env.transform[0].max_steps == 2
    td = env.rollout(3, break_when_any_done=False)
    assert td["next", "step_count"].squeeze(-1).tolist() == [[1, 2, 1], [1, 2, 1]]  # reset after the limit
    assert td["next", "truncated"].squeeze(-1).tolist() == [[False, True, False]] * 2
    assert not td["next", "terminated"].any()
    assert GridWorldCMDP(batch_size=(2,), seed=0).rollout(300)["next", "done"].sum() == 0  # infinite horizon
