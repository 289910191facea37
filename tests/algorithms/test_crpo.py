"""CRPO's switch: the reward while the constraints hold (within a tolerance), else the most violated constraint."""

import pytest
import torch
from tensordict import TensorDict

from torchrl_cmdp.constraints import Constraint, ConstraintSet
from torchrl_cmdp.modules import CRPOSwitch, LagrangeMultiplier, LagrangianAdvantage

COSTS = ConstraintSet([Constraint(7.6, "cost"), Constraint(6.6, "cost")])


def test_the_switch_selects_the_most_violated_constraint_beyond_the_tolerance():
    multiplier = LagrangeMultiplier(COSTS, CRPOSwitch(tolerance=0.5), 1.0, batch_shape=(4,), initial_multiplier=0.0)
    episode_costs = torch.tensor(
        [
            [7.0, 6.0],  # both within: follow the reward
            [8.0, 6.0],  # 0.4 over budget 0: within the tolerance
            [9.0, 7.0],  # violations 1.4 and 0.4: the first
            [8.0, 9.0],  # violations 0.4 and 2.4: the second
        ],
        dtype=torch.float64,
    )
    assert multiplier.step(episode_costs).tolist() == [[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]


def test_the_switched_advantage_is_the_reward_or_minus_the_selected_cost():
    mix = LagrangianAdvantage(COSTS, switch=True)
    adv = torch.tensor([[1.0, -2.0, 3.0], [0.5, 0.5, -1.0]], dtype=torch.float64)
    cost_adv = torch.tensor([[[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]], [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]])
    td = TensorDict(
        advantage=adv, cost_advantage=cost_adv.double(), lagrange_multiplier=torch.tensor([[0.0, 0.0], [0.0, 1.0]]),
        batch_size=[2],
    )  # fmt: skip
    out = mix(td)["lagrangian_advantage"]
    assert out[0].tolist() == adv[0].tolist()  # nothing selected: A_r
    assert out[1].tolist() == pytest.approx([-2.0, -4.0, -6.0])  # constraint 2 selected: −A_c,2 (a cost)
    with pytest.raises(ValueError, match="switch"):
        LagrangianAdvantage(COSTS, switch=True, rescale=True)
    with pytest.raises(ValueError, match="CRPO tolerance"):
        CRPOSwitch(-1.0)


def test_a_violated_utility_is_stepped_up_not_down():
    """A utility (``J ≥ b``) below its threshold is selected like a cost over its budget, and its step follows
    ``σ·A_u = +A_u`` (σ = +1 for a utility, −1 for a cost; docs/algorithms.md §CRPO)."""
    utilities = ConstraintSet([Constraint(192.4, "utility"), Constraint(193.4, "utility")])
    multiplier = LagrangeMultiplier(utilities, CRPOSwitch(tolerance=0.0), 1.0, batch_shape=(3,), initial_multiplier=0.0)
    episode_utilities = torch.tensor([[200.0, 199.0], [150.0, 190.0], [195.0, 20.0]], dtype=torch.float64)
    assert multiplier.step(episode_utilities).tolist() == [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
    mix = LagrangianAdvantage(utilities, switch=True)
    td = TensorDict(
        advantage=torch.tensor([[1.0, -2.0], [1.0, -2.0]], dtype=torch.float64),
        cost_advantage=torch.tensor([[[0.5, 3.0], [-0.5, 4.0]], [[0.5, 3.0], [-0.5, 4.0]]], dtype=torch.float64),
        lagrange_multiplier=torch.tensor([[1.0, 0.0], [0.0, 1.0]]),
        batch_size=[2],
    )
    out = mix(td)["lagrangian_advantage"]
    assert out.tolist() == [[0.5, -0.5], [3.0, 4.0]]
