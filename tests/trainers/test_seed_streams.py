"""A seed is a run of its own on the neural path (docs/conventions.md §seeds, §divergence): its rows do not depend
on the other seeds of the batch, and a seed that diverges is frozen while the others run on unchanged."""

import csv
import json

import pytest
import torch

from tests.conftest import compose_recipe
from torchrl_cmdp.io.checkpoint import TIMING_COLUMNS
from torchrl_cmdp.optim import ProblemAdam

SHORT = ("figure=false", "progress=false", "env.envs_per_seed=4", "env.steps_per_env=50", "algorithm.minibatch_size=50")


def _seed_rows(path, seed):
    with open(path) as f:
        return [
            {k: v for k, v in row.items() if k not in TIMING_COLUMNS}
            for row in csv.DictReader(f)
            if row["seed"] == str(seed)
        ]


@pytest.mark.slow
@pytest.mark.parametrize(
    "env,extra",
    [
        ("cartpole", ("iterations=3", "algorithm=ppo_lag")),  # ppo_lag: each seed stops on its own KL
        ("halfcheetah_velocity", ("iterations=2",)),
    ],
)
def test_a_seeds_rows_are_the_same_alone_and_in_any_batch(tmp_path, env, extra):
    rows = {}
    for name, seeds in (("alone", "[1]"), ("first", "[1,2]"), ("second", "[2,1]")):
        _run_in_process(tmp_path / name, seeds, overrides=(f"env={env}", *extra))
        rows[name] = _seed_rows(tmp_path / name / "metrics.csv", 1)
    assert len(rows["alone"]) == int(extra[0].split("=")[1])
    assert rows["first"] == rows["alone"]
    assert rows["second"] == rows["alone"]


def _run_in_process(run_dir, seeds, inject=None, overrides=("iterations=5",)):
    """safe_control's main (CartPole unless ``overrides`` say otherwise) in this process; ``inject = (iteration,
    problem)``: NaN in that problem's primal loss there."""
    from omegaconf import OmegaConf
    from safe_control import main

    from torchrl_cmdp.updates import epochs

    cfg = OmegaConf.create(compose_recipe("safe_control", f"seeds={seeds}", *SHORT, *overrides))
    original = epochs.LossEpochs.begin
    calls = {"n": 0, "clean": None}

    def begin(self, *args, **kwargs):  # the primal loss of iteration inject[0] is poisoned, the others are not
        if calls["clean"] is not None:
            self.primal_loss.forward = calls["clean"]
            calls["clean"] = None
        if inject is not None and calls["n"] == inject[0]:
            loss_forward = calls["clean"] = self.primal_loss.forward

            def poisoned(td):
                out = loss_forward(td)
                loss = out.get("loss_objective").clone()
                loss[inject[1]] = float("nan")
                out.set("loss_objective", loss)
                return out

            self.primal_loss.forward = poisoned
        calls["n"] += 1
        return original(self, *args, **kwargs)

    epochs.LossEpochs.begin = begin
    try:
        main(cfg, run_dir)
    finally:
        epochs.LossEpochs.begin = original


def test_a_seed_whose_loss_turns_nan_is_frozen_and_the_others_run_on_unchanged(tmp_path):
    _run_in_process(tmp_path / "clean", "[1,2,3]")
    _run_in_process(tmp_path / "nan", "[1,2,3]", inject=(3, 1))  # seed 2's loss is NaN at iteration 3
    for seed in (1, 3):
        assert _seed_rows(tmp_path / "nan" / "metrics.csv", seed) == _seed_rows(
            tmp_path / "clean" / "metrics.csv", seed
        )
    assert [int(r["iteration"]) for r in _seed_rows(tmp_path / "nan" / "metrics.csv", 2)] == [0, 1, 2]
    complete = json.loads((tmp_path / "nan" / "complete.json").read_text())
    assert complete["diverged"] == [{"seed": 2, "iteration": 3}]
    assert json.loads((tmp_path / "clean" / "complete.json").read_text())["diverged"] == []


def test_problem_adam_is_adam_per_problem_and_leaves_masked_problems_untouched():
    torch.manual_seed(0)
    w = torch.randn(3, 4, 2, requires_grad=True)
    solo = [w[p].detach().clone().requires_grad_() for p in range(3)]
    ours = ProblemAdam([w], lr=0.1)
    torch_adams = [torch.optim.Adam([s], lr=0.1) for s in solo]
    active = [torch.tensor([True, True, True]), torch.tensor([True, False, True]), torch.tensor([False, False, True])]
    for mask in active:
        grads = torch.randn(3, 4, 2)
        w.grad = grads.clone()
        before = w.detach().clone()
        ours.step(active=mask)
        assert torch.equal(w.detach()[~mask], before[~mask])  # masked problems: bit for bit as they were
        for p in range(3):
            if mask[p]:
                solo[p].grad = grads[p].clone()
                torch_adams[p].step()
    assert ours.state[w]["step"].tolist() == [2.0, 1.0, 3.0]
    for p in range(3):  # each problem follows torch's Adam with its own step count
        torch.testing.assert_close(w.detach()[p], solo[p].detach(), rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="lr must be"):
        ProblemAdam([w], lr=-1.0)


def test_masked_step_of_any_optimizer_leaves_the_inactive_problems_bit_for_bit():
    from torchrl_cmdp.optim import COCOB
    from torchrl_cmdp.optim.per_seed import masked_step

    torch.manual_seed(0)
    w = torch.randn(3, 5, requires_grad=True)
    optimizer = COCOB([w], alpha=100.0, eps=1e-8, faithful=False)
    for mask in (torch.tensor([True, True, True]), torch.tensor([True, False, True])):
        w.grad = torch.randn(3, 5)
        w.grad[1] = float("nan")  # a diverged problem's gradient must not reach its state
        before = w.detach().clone()
        state = {k: v.clone() for k, v in optimizer.state[w].items() if torch.is_tensor(v)} if optimizer.state else {}
        masked_step(optimizer, mask)
        assert torch.equal(w.detach()[1], before[1]) or mask[1]
        for key, value in state.items():
            if value.shape == w.shape and not mask[1]:
                assert torch.equal(optimizer.state[w][key][1], value[1]), key
        assert torch.isfinite(w.detach()[[0, 2]]).all()
