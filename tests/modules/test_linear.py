"""The replayed linear policies' feature-row memo is exact (docs/reference.md §5.2, §5.3)."""

import pytest
import torch

from torchrl_cmdp.constraints import Constraint, ConstraintSet
from torchrl_cmdp.modules import ReplayedPolicy
from torchrl_cmdp.modules.memo import FeatureRowMemo

CONSTRAINTS = ConstraintSet([Constraint(1.0, "utility"), Constraint(2.0, "utility")])


def _policy(rule, memo_capacity):
    lr = torch.tensor([0.5, 0.05], dtype=torch.float64)
    return ReplayedPolicy(2, 30, 2, CONSTRAINTS, rule, lr=lr, gradient_bound=40.0, memo_capacity=memo_capacity)


@pytest.mark.parametrize("rule", ["npg", "kt"])
@pytest.mark.parametrize("capacity", [1_000_000, 5])
def test_memoised_queries_equal_the_full_replay(rule, capacity):
    memoised, plain = _policy(rule, capacity), _policy(rule, 0)
    g = torch.Generator().manual_seed(0)
    pool = torch.randint(0, 30, (2, 12, 2, 4), generator=g)  # states that recur across iterations
    for _ in range(15):
        w = 10.0 * torch.randn(2, 30, 3, generator=g, dtype=torch.float64)  # large enough for the −25 clip
        lam = torch.rand(2, 2, generator=g, dtype=torch.float64)
        memoised.append_(w, lam)
        plain.append_(w, lam)
        pick = torch.randint(0, 12, (6,), generator=g)
        query = torch.cat([pool[:, pick], pool[:, pick[:2]], torch.randint(0, 30, (2, 3, 2, 4), generator=g)], 1)
        got, expected = memoised(query), plain(query)
        if rule == "kt":
            assert torch.equal(got, expected)  # the same operations in the same order
        else:
            assert torch.allclose(got, expected, atol=1e-9, rtol=0)  # memo steps vs the closed form
        assert got.shape == (2, 11, 2)
    assert 0 < len(memoised._memo) <= capacity and plain._memo is not None and len(plain._memo) == 0


def test_loading_a_history_drops_the_memo():
    a, b = _policy("kt", 1000), _policy("kt", 1000)
    g = torch.Generator().manual_seed(1)
    idx = torch.randint(0, 30, (2, 4, 2, 4), generator=g)
    for p in (a, b):
        for _ in range(3):
            p.append_(torch.randn(2, 30, 3, generator=g, dtype=torch.float64), torch.rand(2, 2, generator=g))
    a(idx)
    a.load_state_dict(b.state_dict())
    assert torch.equal(a(idx), b(idx))


def test_memo_collisions_are_misses_and_the_capacity_holds():
    class Colliding(FeatureRowMemo):
        def _keys(self, problem, rows):
            return [0] * len(rows)

    memo = Colliding(3, capacity=10)
    rows = torch.tensor([[1, 2, 3], [4, 5, 6]])
    problem = torch.zeros(2, dtype=torch.long)
    memo.insert(problem, rows, (torch.tensor([10.0, 20.0]),))
    assert len(memo) == 1  # the second row collides with the first and stays out
    assert memo.lookup(problem, rows).tolist() == [0, -1]
    assert memo.lookup(torch.ones(1, dtype=torch.long), rows[:1]).tolist() == [-1]  # another problem
    small = FeatureRowMemo(3, capacity=1)
    small.insert(problem, rows, (torch.tensor([10.0, 20.0]),))
    assert len(small) == 1 and small.lookup(problem, rows).tolist() == [0, -1]
    with pytest.raises(ValueError, match="memo capacity must be an integer >= 0"):
        FeatureRowMemo(3, capacity=-1)


def test_queries_must_lead_with_the_problem_batch():
    policy = _policy("npg", 10)
    policy.append_(torch.zeros(2, 30, 3, dtype=torch.float64), torch.zeros(2, 2))
    with pytest.raises(ValueError, match="tile_indices must lead with the problem batch 2"):
        policy(torch.zeros(3, 2, 4, dtype=torch.long))
