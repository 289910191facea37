"""One optimiser over the stacked parameters of every seed, each seed stepped as if alone (docs/conventions.md
§seeds): :class:`PerSeedStep` is ``loss.backward(); clip; optimizer.step()`` with the gradient clipped per seed and
only the active seeds stepped."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence

import torch

from torchrl_cmdp.optim.adam import ProblemAdam
from torchrl_cmdp.utils import as_hyperparameter, check_count


class PerSeedStep:
    """``Σ_p loss_p`` backward, each seed's gradient clipped to its own norm, a step of the ``active`` seeds only.

    The seeds are the leading ``problem_dims`` dims of every parameter. The gradient of ``Σ_p loss_p`` with respect
    to seed ``p``'s parameters is the gradient of ``loss_p`` alone, so each seed gets the step it would get in a run
    of its own; an inactive seed (stopped on its KL, or frozen after diverging) keeps its parameters and optimiser
    state bit for bit (:func:`masked_step`).

    Args:
        optimizer: any ``torch.optim.Optimizer`` over the stacked parameters
            (:class:`~torchrl_cmdp.optim.ProblemAdam` keeps one step count per seed).
        max_grad_norm: each seed's gradient norm bound (``inf``: no clipping).
        problem_dims: the number of leading seed dims of the parameters.
    """

    def __init__(
        self, optimizer: torch.optim.Optimizer, max_grad_norm: float = math.inf, problem_dims: int = 1
    ) -> None:
        self.optimizer = optimizer
        self.max_grad_norm = float(as_hyperparameter(max_grad_norm, "max_grad_norm", high_inclusive=True))
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)

    def step(self, per_seed_loss: torch.Tensor, active: torch.Tensor) -> None:
        """One step on ``per_seed_loss [*P]`` for the ``active [*P]`` seeds; no active seed: nothing happens."""
        if not active.any():
            return
        self.optimizer.zero_grad(set_to_none=True)
        per_seed_loss.sum().backward()
        if math.isfinite(self.max_grad_norm):
            params = [p for group in self.optimizer.param_groups for p in group["params"]]
            clip_grad_norm_per_problem(params, self.max_grad_norm, self.problem_dims)
        masked_step(self.optimizer, active)


def masked_step(optimizer: torch.optim.Optimizer, active: torch.Tensor) -> None:
    """``optimizer.step()`` for the ``active [*P]`` problems only: :class:`~torchrl_cmdp.optim.ProblemAdam` masks
    natively (one step count per problem); any other optimiser steps inside :func:`frozen`, which puts the inactive
    problems' parameters and per-entry state back as they were. With no active problem nothing steps."""
    if not active.any():
        return
    if isinstance(optimizer, ProblemAdam):
        optimizer.step(active=active)
        return
    with frozen(optimizer, ~active):
        optimizer.step()


def _per_entry(value: object, param: torch.Tensor) -> bool:
    return torch.is_tensor(value) and value.shape == param.shape


@contextlib.contextmanager
def frozen(optimizer: torch.optim.Optimizer, inactive: torch.Tensor):
    """Inside, the optimiser may step every problem; on exit the ``inactive [*P]`` problems' parameters and their
    optimiser state (every state tensor shaped like its parameter) are restored bit for bit. A state scalar
    shared by all problems (a step count) is not per problem: use :class:`~torchrl_cmdp.optim.ProblemAdam` where
    that matters."""
    if not inactive.any():
        yield
        return
    params = [p for group in optimizer.param_groups for p in group["params"]]
    n = inactive.ndim
    saved = []
    for p in params:
        state = {k: v.clone() for k, v in optimizer.state.get(p, {}).items() if _per_entry(v, p)}
        saved.append((p, p.detach().clone(), state))
    yield
    with torch.no_grad():
        for p, value, state in saved:
            mask = inactive.reshape(*inactive.shape, *([1] * (p.ndim - n)))
            p.copy_(torch.where(mask, value, p))
            current = optimizer.state.get(p, {})
            for key, old in state.items():
                current[key] = torch.where(mask, old, current[key])


def clip_grad_norm_per_problem(params: Sequence[torch.Tensor], max_norm: float, problem_dims: int) -> None:
    """Clip the gradient of each problem (the leading ``problem_dims`` dims of every parameter) to ``max_norm``.

    With ``problem_dims = 0`` this is ``torch.nn.utils.clip_grad_norm_``; with stacked per-seed parameters the
    seeds' norms are computed and clipped separately, so one seed's gradient never scales another's.
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    if problem_dims == 0:
        torch.nn.utils.clip_grad_norm_([p for p in params if p.grad is not None], max_norm)
        return
    squares = sum(g.pow(2).flatten(problem_dims).sum(-1) for g in grads)
    scale = (max_norm / (squares.sqrt() + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.reshape(*scale.shape, *([1] * (g.ndim - problem_dims))))
