"""The estimator behind ``kl_approx`` (and so ``target_kl``), one named choice in every sampled-policy loss
(docs/neural.md §KL): ``"log_ratio"`` ``−ℓ`` (TorchRL's ``ClipPPOLoss``) or ``"ratio"`` ``(e^ℓ − 1) − ℓ``."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import ClipPPOLoss

from torchrl_cmdp.algorithms import check_hyperparameters
from torchrl_cmdp.modules.networks import make_actor
from torchrl_cmdp.objectives import LagrangianPGLoss, SMDPOLoss
from torchrl_cmdp.objectives.common import approximate_kl
from torchrl_cmdp.objectives.ppo import PerSampleClipPPOLoss

N = 32


def test_the_two_estimators_by_hand():
    log_ratio = torch.tensor([math.log(0.5), 0.0, math.log(2.0)], dtype=torch.float64)
    assert approximate_kl(log_ratio, "log_ratio").tolist() == pytest.approx([math.log(2), 0.0, -math.log(2)])
    expected = [0.5 - 1 + math.log(2), 0.0, 2 - 1 - math.log(2)]  # (r − 1) − log r: 0.1931, 0, 0.3069
    assert approximate_kl(log_ratio, "ratio").tolist() == pytest.approx(expected)


def _batch():
    """An actor's samples, then the actor moved: ``ℓ ≠ 0`` at the stored actions."""
    torch.manual_seed(3)
    actor = make_actor(3, Bounded(-1.0, 1.0, shape=(N, 2)), num_cells=[8], activation="tanh", distribution="normal")
    td = TensorDict(observation=torch.randn(N, 3), batch_size=[N])
    with torch.no_grad():
        actor(td)
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
        log_ratio = actor.get_dist(td).log_prob(td["action"]) - td["action_log_prob"]
    td["advantage"] = torch.randn(N, 1)
    return actor, td, log_ratio


@pytest.mark.parametrize("estimator", ["log_ratio", "ratio"])
def test_clip_ppo_kl_approx_per_sample_and_mean_is_the_named_estimator(estimator):
    actor, td, log_ratio = _batch()
    expected = approximate_kl(log_ratio, estimator)
    assert log_ratio.abs().max() > 0.05  # the actor moved
    per_sample = PerSampleClipPPOLoss(actor, None, critic_coeff=None, reduction="none", kl_approx=estimator)
    assert torch.allclose(per_sample(td.clone())["kl_approx"].reshape(-1), expected, atol=1e-6)
    mean = PerSampleClipPPOLoss(actor, None, critic_coeff=None, kl_approx=estimator)
    assert mean(td.clone())["kl_approx"].item() == pytest.approx(expected.mean().item(), abs=1e-6)


def test_clip_ppo_log_ratio_is_torchrls_own_kl_approx_bit_for_bit():
    actor, td, _ = _batch()
    ours = PerSampleClipPPOLoss(actor, None, critic_coeff=None)(td.clone())
    theirs = ClipPPOLoss(actor, None, critic_coeff=None)(td.clone())
    assert torch.equal(ours["kl_approx"], theirs["kl_approx"])
    assert torch.equal(ours["loss_objective"], theirs["loss_objective"])


@pytest.mark.parametrize("loss_class", [SMDPOLoss, LagrangianPGLoss])
@pytest.mark.parametrize("estimator", ["log_ratio", "ratio"])
def test_the_library_losses_kl_approx_is_the_named_estimator(loss_class, estimator):
    actor, td, log_ratio = _batch()
    extra = {"eta": 1.0} if loss_class is SMDPOLoss else {}
    loss = loss_class(actor, reduction="none", kl_approx=estimator, **extra)
    assert torch.allclose(loss(td.clone())["kl_approx"].reshape(-1), approximate_kl(log_ratio, estimator), atol=1e-6)
    default = loss_class(actor, reduction="none", **extra)  # the default: (r − 1) − log r
    assert torch.allclose(default(td.clone())["kl_approx"].reshape(-1), approximate_kl(log_ratio, "ratio"), atol=1e-6)


def test_an_unknown_estimator_is_one_line_naming_it():
    actor, _, _ = _batch()
    with pytest.raises(ValueError, match=r"kl_approx must be one of \['log_ratio', 'ratio'\], got 'k2'"):
        PerSampleClipPPOLoss(actor, None, critic_coeff=None, kl_approx="k2")
    with pytest.raises(ValueError, match="kl_approx must be one of"):
        SMDPOLoss(actor, eta=1.0, kl_approx="k2")
    with pytest.raises(ValueError, match="algorithm.primal.kl_approx"):
        check_hyperparameters("ppo_lag", {"primal": {"kl_approx": "k2"}}, "neural")
