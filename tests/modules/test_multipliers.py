import pytest
import torch

from torchrl_cmdp.constraints import Constraint, ConstraintSet
from torchrl_cmdp.envs import gridworld_model
from torchrl_cmdp.exact.lp import dual_bound
from torchrl_cmdp.modules import COCOB, LagrangeMultiplier, ProjectedGradientDescent

UTILITY = ConstraintSet([Constraint(1.5, "utility")])
TWO = ConstraintSet([Constraint(1.0, "utility", "a"), Constraint(2.0, "cost", "b")])


def test_projected_gradient_descent_by_hand():
    lam = LagrangeMultiplier(TWO, ProjectedGradientDescent(0.5), max_multiplier=[10.0, 10.0], initial_multiplier=1.0)
    # utility a: slack = J − 1 = −2 → λ = 1 + 0.5·2 = 2; cost b: slack = 2 − J = −1 → λ = 1 + 0.5 = 1.5
    assert lam.step(torch.tensor([-1.0, 3.0])).tolist() == [2.0, 1.5]
    # satisfied constraints push λ down and the projection stops at 0
    assert lam.step(torch.tensor([10.0, -10.0])).tolist() == [0.0, 0.0]


def test_projection_bounds_hold_batched_with_per_entry_step_sizes():
    lr = torch.tensor([1e-3, 1.0, 100.0])
    lam = LagrangeMultiplier(
        UTILITY, ProjectedGradientDescent(lr), max_multiplier=4.0, batch_shape=(3,), initial_multiplier=1.0
    )
    # J_c = −100: slack −101.5, so λ = 1 + lr · 101.5, clipped at 4
    assert lam.step(torch.full((3, 1), -100.0))[:, 0].tolist() == pytest.approx([1.1015, 4.0, 4.0])
    for jc in (0.0, 100.0, -1e6, 1e6):
        value = lam.step(torch.full((3, 1), jc))
        assert (value >= 0).all() and (value <= 4.0).all()
    assert lam.value[:, 0].tolist() == [0.0, 0.0, 0.0]


def test_max_value_defaults_to_twice_the_dual_bound():
    model = gridworld_model(0.9)
    lam = LagrangeMultiplier(
        model.constraints, ProjectedGradientDescent(0.01), 2.0 * dual_bound(model), initial_multiplier=1.0
    )
    assert lam.max_value.item() == pytest.approx(2 * 9.4583, abs=1e-3)


def _cocob_by_hand(gs, alpha, textbook, w1=1.0, lam_max=100.0):
    L = G = theta = reward = 0.0
    lam, out = w1, []
    for g in gs:
        w_t = lam if textbook else w1
        L, G, theta = max(L, abs(g)), G + abs(g), theta + g
        reward = max(reward + (w_t - w1) * g, 0.0)
        beta = 0.0 if L == 0 else theta / (L * max(G + L, alpha * L))
        lam = min(max(w1 + beta * (L + reward), 0.0), lam_max)
        out.append(lam)
    return out


@pytest.mark.parametrize("textbook", [False, True])
def test_cocob_matches_hand_computed_steps(textbook):
    jc = [0.5, 1.0, 2.5, 1.4, 3.0, 0.0]  # slack = J − 1.5, input g = −slack
    lam = LagrangeMultiplier(UTILITY, COCOB(5.0, faithful=not textbook), max_multiplier=100.0, initial_multiplier=1.0)
    got = [lam.step(torch.tensor([j], dtype=torch.float64)).item() for j in jc]
    expected = _cocob_by_hand([1.5 - j for j in jc], 5.0, textbook)
    assert got == pytest.approx(expected, abs=1e-12)
    # first step: L = G = θ = 1, β = 1 / (1 · max(2, 5)) = 0.2, λ = 1 + 0.2 · 1 = 1.2
    assert got[0] == pytest.approx(1.2)


def test_cocob_with_zero_gradient_stays_at_w1():
    lam = LagrangeMultiplier(UTILITY, COCOB(100.0), max_multiplier=10.0, initial_multiplier=1.0)
    assert lam.step(torch.tensor([1.5], dtype=torch.float64)).item() == 1.0


def test_state_dict_is_complete_and_round_trips():
    lam = LagrangeMultiplier(
        TWO, COCOB(torch.tensor([5.0, 50.0])), max_multiplier=7.0, batch_shape=(2,), initial_multiplier=1.0
    )
    for j in ([[0.0, 3.0], [2.0, 1.0]], [[0.5, 2.5], [1.0, 4.0]]):
        lam.step(torch.tensor(j, dtype=torch.float64))
    sd = lam.state_dict()
    assert {
        "value",
        "max_value",
        "rule.alpha",
        "rule.max_grad",
        "rule.sum_abs_grad",
        "rule.sum_grad",
        "rule.reward",
        "rule.initial",
    } <= set(sd)
    clone = LagrangeMultiplier(
        TWO, COCOB(torch.tensor([5.0, 50.0])), max_multiplier=7.0, batch_shape=(2,), initial_multiplier=1.0
    )
    clone.load_state_dict(sd)
    nxt = torch.tensor([[1.0, 1.0], [0.0, 0.0]], dtype=torch.float64)
    assert torch.equal(clone.step(nxt), lam.step(nxt))


@pytest.mark.parametrize("bad", [-0.1, 0.0, float("nan")])
def test_invalid_step_sizes_are_rejected(bad):
    with pytest.raises(ValueError, match=r"dual.lr \(alpha_lambda\) must be in \(0.0, inf\)"):
        ProjectedGradientDescent(bad)
    with pytest.raises(ValueError, match=r"dual.alpha \(COCOB\) must be in"):
        COCOB(torch.tensor([1.0, bad]))


def test_invalid_bounds_are_rejected():
    with pytest.raises(ValueError, match=r"max_multiplier \(lambda_max\) must be in"):
        LagrangeMultiplier(UTILITY, ProjectedGradientDescent(0.1), max_multiplier=-1.0, initial_multiplier=1.0)
    with pytest.raises(ValueError, match=r"initial_multiplier \(lambda_0\) must be in \[0.0, inf\)"):
        LagrangeMultiplier(UTILITY, ProjectedGradientDescent(0.1), max_multiplier=0.5, initial_multiplier=-1.0)


def test_initial_multiplier_above_the_bound_is_clipped_with_a_warning():
    with pytest.warns(UserWarning, match="exceeds lambda_max"):
        lam = LagrangeMultiplier(UTILITY, ProjectedGradientDescent(0.1), max_multiplier=0.5, initial_multiplier=1.0)
    assert torch.equal(lam.value, torch.full_like(lam.value, 0.5))


def test_cocob_restart_starts_a_new_bettor_where_the_slack_flips_sign():
    """g = −slack = [−1, −1, +2] from λ₀ = 0, α = 50, textbook form. One bettor: after the third step θ = 0, so
    λ = 0 although the constraint is now violated. Restarted at the flip: L = 2, G = 2, θ = 2, Reward = 0, so
    β = 2 / (2 · max(2 + 2, 50 · 2)) = 0.01 and λ = 0 + 0.01 · (2 + 0) = 0.02 (by hand)."""
    from torchrl_cmdp.modules import COCOB

    for restart, expected in ((False, 0.0), (True, 0.02)):
        rule = COCOB(50.0, faithful=False, restart=restart)
        rule.reset_state(torch.zeros(1, dtype=torch.float64))
        lam = torch.zeros(1, dtype=torch.float64)
        for g in (-1.0, -1.0, 2.0):
            lam = rule(lam, torch.tensor([-g], dtype=torch.float64)).clamp_min(0.0)
        assert lam.item() == pytest.approx(expected, abs=1e-12)
    assert "last_grad" not in COCOB(50.0).state_dict()  # the one-bettor form's state is as before


def _cocob_path(rule, gradients):
    rule.reset_state(torch.zeros(1, dtype=torch.float64))
    lam, path = torch.zeros(1, dtype=torch.float64), []
    for g in gradients:
        lam = rule(lam, torch.tensor([-g], dtype=torch.float64)).clamp_min(0.0)
        path.append(lam.item())
    return path


def test_cocob_projected_bettor_stops_banking_slack_below_zero():
    """g = [−1, −1, +2] from λ₀ = 0, α = 50, textbook form, projected (Cutkosky & Orabona's reduction), by hand:
    step 1: w = 0, L = G = 1, θ = −1, bet = −1/max(2, 50) = −0.02; step 2: w = −0.02 < 0 so g̃ = max(−1, 0) = 0,
    nothing changes; step 3: g̃ = 2, L = 2, G = 3, θ = 1, Reward = max((−0.02 − 0)·2, 0) = 0,
    β = 1/(2·max(5, 100)) = 0.005, λ = 0.005·2 = 0.01 (the one bettor: 0, θ = 0)."""
    from torchrl_cmdp.modules import COCOB

    path = _cocob_path(COCOB(50.0, faithful=False, projected=True), (-1.0, -1.0, 2.0))
    assert path == pytest.approx([0.0, 0.0, 0.01], abs=1e-12)
    assert _cocob_path(COCOB(50.0, faithful=False), (-1.0, -1.0, 2.0))[-1] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("faithful", [True, False])
@pytest.mark.parametrize("projected", [True, False])
def test_cocob_is_invariant_to_the_scale_of_the_slack(faithful, projected):
    """Every λ_t is unchanged when every gradient is multiplied by c > 0: a slack in budget units (Ĉ − d)/d plays as
    Ĉ − d (docs/algorithms.md §CBP)."""
    from torchrl_cmdp.modules import COCOB

    g = torch.randn(40, generator=torch.Generator().manual_seed(0), dtype=torch.float64).add(0.3).tolist()
    base = _cocob_path(COCOB(5.0, faithful=faithful, projected=projected), g)
    scaled = _cocob_path(COCOB(5.0, faithful=faithful, projected=projected), [x / 25.0 for x in g])
    assert max(base) > 0.05  # the path moves
    assert scaled == pytest.approx(base, rel=1e-9, abs=1e-12)
