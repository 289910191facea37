"""Adam over stacked per-problem parameters, with one step count per problem and masked steps
(docs/conventions.md §seeds, §divergence)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import torch

from torchrl_cmdp.utils import as_hyperparameter, check_count


class ProblemAdam(torch.optim.Optimizer):
    """Adam (Kingma & Ba 2015, as ``torch.optim.Adam`` without weight decay) on parameters whose leading
    ``problem_dims`` dims are independent problems (stacked per-seed networks), each problem with its own step
    count ``t_p``:

    ``m ← β₁ m + (1 − β₁) g``, ``v ← β₂ v + (1 − β₂) g²``,
    ``θ ← θ − lr · (m / (1 − β₁^{t_p})) / (√(v / (1 − β₂^{t_p})) + ε)``.

    ``step(active=mask)`` steps only the problems where ``mask [*P]`` is true: the others keep their parameters,
    moments and step count bit for bit (a seed whose actor stopped on its KL, or one that diverged). So a problem's
    trajectory never depends on how many other problems share the parameters or when they stop — torch's Adam keeps
    one step count per tensor, which a problem that skips steps would share with the others.

    Args:
        params: the parameters (each led by the problem dims).
        lr: step size ``> 0``.
        problem_dims: the number of leading problem dims (≥ 1).
        betas: ``(β₁, β₂)`` in ``[0, 1)``.
        eps: ``ε > 0``.
    """

    def __init__(
        self,
        params: Iterable[torch.Tensor],
        lr: float,
        problem_dims: int = 1,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        lr = float(as_hyperparameter(lr, "lr"))
        beta1 = float(as_hyperparameter(betas[0], "betas[0]", low_inclusive=True, high=1.0))
        beta2 = float(as_hyperparameter(betas[1], "betas[1]", low_inclusive=True, high=1.0))
        eps = float(as_hyperparameter(eps, "eps"))
        self.problem_dims = check_count(problem_dims, "problem_dims")
        super().__init__(params, {"lr": lr, "betas": (beta1, beta2), "eps": eps})

    @torch.no_grad()
    def step(self, closure=None, active: torch.Tensor | None = None):  # type: ignore[override]
        """One step for the ``active [*P]`` problems (``None``: all). A parameter without a gradient counts as a zero
        gradient (its moments decay); all of a group's parameters move in a handful of operations on one flat
        ``[P, D]`` buffer."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for index, group in enumerate(self.param_groups):
            self._step_group(index, group, active)
        return loss

    def _flat_state(self, index: int, params: list[torch.Tensor]) -> _FlatGroup:
        """The group's moments as flat ``[P, D]`` buffers whose column blocks are the parameters' ``exp_avg`` and
        ``exp_avg_sq`` (views), its ``[*P]`` step counts, and an update buffer laid out alike with its views;
        created at the first step, rebuilt after a load (which replaces the state's tensors)."""
        flat = self.__dict__.setdefault("_flat", {}).get(index)  # not in the state: a state dict holds the views
        if (
            flat is not None
            and len(flat.exp_avg_views) == len(params)
            and all(self.state[p].get("exp_avg") is view for p, view in zip(params, flat.exp_avg_views, strict=False))
        ):
            return flat
        n = self.problem_dims
        problems = params[0].shape[:n]
        rows = math.prod(problems)
        first = self.state[params[0]]
        blocks = [(self.state[p].get("exp_avg"), self.state[p].get("exp_avg_sq"), p) for p in params]
        m = torch.cat([(a if a is not None else torch.zeros_like(p)).reshape(rows, -1) for a, _, p in blocks], 1)
        v = torch.cat([(b if b is not None else torch.zeros_like(p)).reshape(rows, -1) for _, b, p in blocks], 1)
        step = first.get("step", torch.zeros(problems, dtype=torch.float64, device=params[0].device)).clone()
        offsets, total = [], 0
        for p in params:
            width = p[(0,) * n].numel() if n else p.numel()
            offsets.append((total, width))
            total += width
        update = torch.empty_like(m)

        def views(buffer: torch.Tensor) -> list[torch.Tensor]:
            return [buffer[:, o : o + w].view(p.shape) for p, (o, w) in zip(params, offsets, strict=True)]

        flat = _FlatGroup(m, v, rows, problems, views(m), views(update), update)
        for p, m_view, v_view in zip(params, flat.exp_avg_views, views(v), strict=True):
            self.state[p]["exp_avg"], self.state[p]["exp_avg_sq"], self.state[p]["step"] = m_view, v_view, step
        self._flat[index] = flat
        return flat

    def _step_group(self, index: int, group: dict, active: torch.Tensor | None) -> None:
        params = list(group["params"])
        if not params:
            return
        lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
        flat = self._flat_state(index, params)
        m, v, rows, problems = flat.exp_avg, flat.exp_avg_sq, flat.rows, flat.problems
        mask = torch.ones(problems, dtype=torch.bool, device=m.device) if active is None else active.reshape(problems)
        if not mask.any():
            return
        grad = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(rows, -1) for p in params], 1)
        # an inactive problem: zero gradient, decay factors of 1 and a step size of 0 leave its entries exactly as
        # they were (x + 0·y = x), so every operation runs in place on the whole batch
        on = mask.reshape(rows, 1)
        grad = torch.where(on, grad, 0.0)
        previous = self.state[params[0]]["step"]
        step = previous + mask.to(previous)  # a new tensor: a loaded state dict may share the old one
        for p in params:
            self.state[p]["step"] = step
        counts = step.reshape(rows, 1)
        m.lerp_(grad, (on * (1 - beta1)).to(m.dtype))
        v.mul_(torch.where(on, beta2, 1.0).to(v.dtype)).addcmul_(grad, grad, value=1 - beta2)
        stepped = counts > 0  # a problem never stepped has no bias correction (and a step size of 0)
        step_size = torch.where(on & stepped, lr / (1 - beta1**counts), 0.0).to(m.dtype)
        bias2_sqrt = torch.where(stepped, (1 - beta2**counts).sqrt(), 1.0).to(v.dtype)
        torch.div(m * step_size, (v.sqrt() / bias2_sqrt).add_(eps), out=flat.update)
        for p, update in zip(params, flat.update_views, strict=True):
            p.sub_(update)


@dataclass
class _FlatGroup:
    """A parameter group's flat ``[rows, D]`` layout (column blocks in parameter order) and views into it."""

    exp_avg: torch.Tensor
    exp_avg_sq: torch.Tensor
    rows: int
    problems: torch.Size
    exp_avg_views: list[torch.Tensor]
    update_views: list[torch.Tensor]
    update: torch.Tensor
