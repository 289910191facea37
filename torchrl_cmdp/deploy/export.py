"""A seed's deterministic policy as a ``torch.export`` program: observations in, actions out, plain torch only
(docs/conventions.md §export).

The program is :class:`DeterministicPolicy` — the observation normalisation, the actor's MLP and its deterministic
head — built from the same parameters as :func:`~torchrl_cmdp.deploy.policy.load_policy`, so its actions are the
loaded module's under ``ExplorationType.DETERMINISTIC``. ``torch.export.load(path).module()(obs)`` runs it where
neither torchrl, tensordict nor torchrl_cmdp is installed.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import torch
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.modules import TanhNormal

from torchrl_cmdp.deploy.policy import ObservationScaler, build_policy, policy_path
from torchrl_cmdp.io.policy import read_policy


class DeterministicPolicy(nn.Module):
    """``obs [..., D] → action``: ``(obs − loc)/scale`` (when the run normalised), the MLP, then the head of the
    actor's distribution — the mean for ``normal`` (the state-independent σ dropped), ``tanh`` of the location mapped
    onto the bounds for ``tanh_normal`` (TorchRL's ``TanhNormal.deterministic_sample``), the arg-max for a categorical
    actor (an index, or one-hot for a ``OneHot`` spec)."""

    def __init__(
        self,
        scaler: ObservationScaler | None,
        net: nn.Module,
        head: str,
        low: torch.Tensor | None = None,
        high: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        self.scaler = scaler if scaler is not None else nn.Identity()
        self.net, self.head = net, head
        if low is not None and high is not None:
            self.register_buffer("low", low.clone())
            self.register_buffer("high", high.clone())

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        out = self.net(self.scaler(observation))
        if self.head == "normal":
            return out
        if self.head == "tanh_normal":
            loc = out[..., : out.shape[-1] // 2]
            return self.low + (self.high - self.low) * (torch.tanh(loc) + 1) / 2
        index = out.argmax(-1)
        if self.head == "onehot":
            return nn.functional.one_hot(index, out.shape[-1])  # int64, as OneHotCategorical's mode
        return index


def deterministic_module(policy: TensorDictSequential, record_config: dict) -> DeterministicPolicy:
    """The plain module of a one-seed policy from :func:`~torchrl_cmdp.deploy.policy.build_policy`."""
    scaler = policy[0].module if len(policy) == 2 else None
    actor = policy[-1]
    net = copy.deepcopy(actor.module[0].module)  # the TensorOutputModule's network
    spec = record_config["action_spec"]
    distribution = record_config["network"]["distribution"]
    if spec["kind"] in ("categorical", "onehot"):
        return DeterministicPolicy(copy.deepcopy(scaler), net, spec["kind"])
    if distribution == "normal":
        return DeterministicPolicy(copy.deepcopy(scaler), net[0], "normal")  # net[1]: the state-independent σ
    if distribution == "tanh_normal":
        _check_tanh_normal()
        return DeterministicPolicy(copy.deepcopy(scaler), net[0], "tanh_normal", spec["low"], spec["high"])
    raise ValueError(f"no deterministic head for the distribution {distribution!r}.")


def _check_tanh_normal() -> None:
    """The head above is TorchRL's ``TanhNormal`` deterministic sample; check the class still computes it so."""
    dist = TanhNormal(torch.zeros(1), torch.ones(1), low=torch.tensor([-2.0]), high=torch.tensor([4.0]))
    if not torch.allclose(dist.deterministic_sample, torch.tensor([1.0])):
        raise RuntimeError("TorchRL's TanhNormal deterministic sample is no longer the mapped tanh of its location.")


def export_policy(
    run_dir: str | os.PathLike, seed: int, path: str | os.PathLike | None = None, *, policy: str = "policy"
) -> Path:
    """Write seed ``seed``'s deterministic policy of ``run_dir`` as a ``torch.export`` program (default
    ``<run_dir>/policy_seed<seed>.pt2``, ``best_policy_seed<seed>.pt2`` for the best policy); a batch dim of any
    size."""
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed must be one integer seed of the run, got {seed!r}.")
    record = read_policy(policy_path(run_dir, policy), kind="neural")
    module = deterministic_module(build_policy(record, seed), record["config"]).eval()
    module.requires_grad_(False)  # a deployed policy: its actions carry no autograd graph
    example = torch.zeros(2, record["config"]["observation_dim"])
    batch = torch.export.Dim("batch", min=1)
    program = torch.export.export(module, (example,), dynamic_shapes=({0: batch},))
    path = Path(run_dir) / f"{policy}_seed{seed}.pt2" if path is None else Path(path)
    torch.export.save(program, path)
    return path
