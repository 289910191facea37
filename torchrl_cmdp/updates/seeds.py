"""Which seeds still step during one primal update, and the networks to give back to a seed that diverges
(docs/conventions.md §divergence)."""

from __future__ import annotations

from collections.abc import Iterable

import torch
from tensordict import TensorDictBase


class SeedMasks:
    """Three ``[*P]`` masks over the seeds of one update: ``healthy`` (not diverged), ``actor`` (its actor still
    steps: healthy and not stopped on its KL) and ``critic`` (its critics still step). A seed isolated before the
    update (``dead``) is in none of them; one whose loss or parameters stop being finite leaves all three and is
    reported in :attr:`diverged`.

    Args:
        dead: ``[*P]``, the seeds isolated before this update.
        actor: ``False``: no actor steps here (a trust-region step moved it already).
    """

    def __init__(self, dead: torch.Tensor, actor: bool = True) -> None:
        self.dead = dead
        self.healthy = ~dead
        self.actor = self.healthy & actor
        self.critic = self.healthy.clone()

    def keep(self, ok: torch.Tensor) -> None:
        """Every seed not ``ok`` (``[*P]``) leaves the three masks."""
        self.healthy, self.actor, self.critic = self.healthy & ok, self.actor & ok, self.critic & ok

    def keep_finite(self, *losses: dict[str, torch.Tensor]) -> None:
        """A stepping seed with a non-finite per-seed loss in ``losses`` diverges."""
        finite = torch.ones_like(self.healthy)
        for values in losses:
            for value in values.values():
                finite &= torch.isfinite(value.detach())
        self.keep(~((self.actor | self.critic) & ~finite))

    @property
    def diverged(self) -> torch.Tensor:
        """``[*P]``: the seeds that diverged in this update."""
        return ~self.healthy & ~self.dead


class NetworkSnapshot:
    """The parameters of ``networks`` as they were when taken; :meth:`restore` gives them back to some seeds."""

    def __init__(self, networks: Iterable[torch.Tensor]) -> None:
        self.networks = list(networks)
        self.values = [p.detach().clone() for p in self.networks]

    @torch.no_grad()
    def restore(self, seeds: torch.Tensor) -> None:
        """The ``seeds [*P]`` get their parameters back; the others keep theirs."""
        n = seeds.ndim
        for p, old in zip(self.networks, self.values, strict=True):
            p.copy_(torch.where(seeds.reshape(*seeds.shape, *([1] * (p.ndim - n))), old, p))


def parameters_finite(params: Iterable[torch.Tensor], problem_dims: int) -> torch.Tensor:
    """``[*P]``: every parameter entry of the seed is finite."""
    out = None
    for p in params:
        ok = torch.isfinite(p.detach()).flatten(problem_dims).all(-1) if p.ndim > problem_dims else torch.isfinite(p)
        out = ok if out is None else out & ok
    return torch.ones((), dtype=torch.bool) if out is None else out


def per_seed_means(losses: TensorDictBase, problems: torch.Size) -> dict[str, torch.Tensor]:
    """Each ``loss_*`` and ``kl_approx`` entry of a loss's output (per sample, led by the seeds) as its mean per
    seed (an entry already per seed as it is)."""
    n = len(problems)
    return {
        key: value.reshape(*problems, -1).mean(-1) if value.ndim > n else value.reshape(problems)
        for key, value in losses.items()
        if isinstance(key, str) and (key.startswith("loss_") or key == "kl_approx")
    }
