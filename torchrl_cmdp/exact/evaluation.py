"""Exact, batched policy evaluation on a known tabular CMDP (SPEC §1)."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from torchrl_cmdp.envs.tabular import TabularCMDP


def evaluate_policies(model: TabularCMDP, probs: torch.Tensor, occupancy: bool = False) -> TensorDict:
    """Evaluate many policies at once, exactly.

    ``V = (I − γ P_π)⁻¹ r_π``, ``Q = r + γ P V``, ``A = Q − V``, ``J = ρᵀ V`` for the reward and every constraint
    signal (SPEC §1: unnormalised discounted sums).

    Args:
        model: the CMDP.
        probs: policies ``π[*B, S, A]``.
        occupancy: also return the normalised discounted state occupancy
            ``d^π = (1 − γ) ρᵀ (I − γ P_π)⁻¹`` (sums to 1) under ``"state_occupancy"``.

    Returns:
        A TensorDict of batch size ``B`` with ``v_reward [*B, S]``, ``v_cost [*B, S, K]``,
        ``q_reward [*B, S, A]``, ``q_cost [*B, S, A, K]``, ``j_reward [*B]``, ``j_cost [*B, K]``.
    """
    S, A = model.n_states, model.n_actions
    if probs.shape[-2:] != (S, A):
        raise ValueError(f"probs must end in (S, A) = {(S, A)}, got shape {tuple(probs.shape)}.")
    P = model.P.to(probs)
    signals = torch.cat([model.reward.unsqueeze(-1), model.cost], -1).to(probs)  # [S, A, 1+K]
    # Σ_a π(a|s) [P(·|s, a), r(s, a), c(s, a)] for every s at once: one bmm over the state dim.
    flat = probs.reshape(-1, S, A).transpose(0, 1)  # [S, B, A]
    mixed = torch.bmm(flat, torch.cat([P, signals], -1)).transpose(0, 1).reshape(*probs.shape[:-1], -1)
    P_pi, signal_pi = mixed[..., :S], mixed[..., S:]
    system = torch.eye(S, dtype=probs.dtype, device=probs.device) - model.gamma * P_pi
    V = torch.linalg.solve(system, signal_pi)  # [*B, S, 1+K]
    Q = signals + model.gamma * torch.einsum("sat,...tk->...sak", P, V)
    J = torch.einsum("s,...sk->...k", model.rho.to(probs), V)
    out = TensorDict(
        v_reward=V[..., 0],
        v_cost=V[..., 1:],
        q_reward=Q[..., 0],
        q_cost=Q[..., 1:],
        j_reward=J[..., 0],
        j_cost=J[..., 1:],
        batch_size=probs.shape[:-2],
    )
    if occupancy:
        rho = model.rho.to(probs).expand(*probs.shape[:-2], S).unsqueeze(-1)
        d = torch.linalg.solve(system.transpose(-1, -2), rho).squeeze(-1)
        out.set("state_occupancy", (1.0 - model.gamma) * d)
    return out
