"""Adam over stacked per-problem parameters, with one step count per problem and masked steps
(docs/conventions.md §seeds, §divergence)."""

from __future__ import annotations

from collections.abc import Iterable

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
        """One step for the ``active`` problems (``None``: all); parameters without a gradient are skipped."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        n = self.problem_dims
        for group in self.param_groups:
            lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                problems = p.shape[:n]
                state = self.state[p]
                if not state:
                    state["step"] = torch.zeros(problems, dtype=torch.float64, device=p.device)
                    state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                mask = torch.ones(problems, dtype=torch.bool, device=p.device) if active is None else active
                if not mask.any():
                    continue
                shape = (*problems, *([1] * (p.ndim - n)))
                step = torch.where(mask, state["step"] + 1, state["step"])
                grad = p.grad
                exp_avg = torch.lerp(state["exp_avg"], grad, 1 - beta1)
                exp_avg_sq = state["exp_avg_sq"] * beta2 + (1 - beta2) * grad * grad
                bias1 = (1 - beta1 ** step).to(p.dtype).reshape(shape)
                bias2_sqrt = (1 - beta2 ** step).sqrt().to(p.dtype).reshape(shape)
                update = (exp_avg / bias1) / (exp_avg_sq.sqrt() / bias2_sqrt + eps)
                m = mask.reshape(shape)
                p.copy_(torch.where(m, p - lr * update, p))
                state["exp_avg"] = torch.where(m, exp_avg, state["exp_avg"])
                state["exp_avg_sq"] = torch.where(m, exp_avg_sq, state["exp_avg_sq"])
                state["step"] = step
        return loss
