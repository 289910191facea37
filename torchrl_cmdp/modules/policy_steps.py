"""Closed-form policy steps shared by the tabular updates and the replayed linear policies (docs/reference.md §5.2,
§5.3)."""

from __future__ import annotations

import torch

from torchrl_cmdp.utils import expand_right


def npg_step(log_probs: torch.Tensor, q_value: torch.Tensor, lr: torch.Tensor, entropy: float = 0.0) -> torch.Tensor:
    """``π' ∝ π · exp(α [Q_L − τ·max(log π, −25)])`` with π clipped at 1e-11 first (docs/reference.md §5.2), in log
    space.

    With ``τ = 0`` this is the tabular update ``π' ∝ π exp(α Q_L)``. ``lr`` broadcasts from the left.
    """
    lr = expand_right(lr.to(q_value), q_value.ndim)
    if entropy:
        log_probs = log_probs.clamp_min(torch.log(torch.tensor(1e-11, dtype=log_probs.dtype)))
        q_value = q_value - entropy * log_probs.clamp_min(-25.0)
    logits = log_probs + lr * q_value
    return logits - torch.logsumexp(logits, -1, keepdim=True)


def kt_step(
    sum_grad: torch.Tensor,
    wealth: torch.Tensor,
    bet: torch.Tensor,
    grad: torch.Tensor,
    probs: torch.Tensor,
    step: int | torch.Tensor,
    initial_probs: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """One KT expert-advice step, actions as experts (Orabona & Pál 2016, Alg. 2; docs/reference.md §5.3).

    ``g̃ = g − ⟨g, π⟩`` (then ``max(g̃, 0)`` where ``w ≤ 0``); ``sum_g += g̃``; ``wealth += g̃ w``;
    ``w = sum_g · wealth / t``; ``π' = π₁ max(0, w) / ‖·‖₁`` (``π₁`` where the norm is 0).
    Returns the new ``(sum_g, wealth, w, π')``.
    """
    g_tilde = grad - (grad * probs).sum(-1, keepdim=True)
    g_tilde = torch.where(bet <= 0, g_tilde.clamp_min(0.0), g_tilde)
    sum_grad = sum_grad + g_tilde
    wealth = wealth + g_tilde * bet
    bet = sum_grad * wealth / step
    return sum_grad, wealth, bet, kt_policy(initial_probs, bet)


def kt_policy(initial_probs: torch.Tensor, bet: torch.Tensor) -> torch.Tensor:
    """The policy of KT bets with actions as experts: ``π = π₁ max(0, w) / ‖·‖₁`` (``π₁`` where the norm is 0)."""
    p_hat = initial_probs * bet.clamp_min(0.0)
    norm = p_hat.sum(-1, keepdim=True)
    return torch.where(norm > 0, p_hat / norm.clamp_min(torch.finfo(p_hat.dtype).tiny), initial_probs)
