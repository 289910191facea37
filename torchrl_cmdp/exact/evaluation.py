"""Exact, batched policy evaluation on a known tabular CMDP (docs/reference.md §1)."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from torchrl_cmdp.envs.tabular import TabularCMDP


class PolicyEvaluator:
    """Evaluates many policies at once, exactly, with the model's tensors laid out once.

    ``V = (I − γ P_π)⁻¹ r_π``, ``Q = r + γ P V``, ``J = ρᵀ V`` for the reward and every constraint signal
    (docs/reference.md §1: unnormalised discounted sums).

    Args:
        model: the CMDP.
        dtype: the dtype of the computation (float64 reproduces the reference code's NumPy numbers).
    """

    def __init__(self, model: TabularCMDP, dtype: torch.dtype = torch.float64) -> None:
        self.model = model
        S, A = model.n_states, model.n_actions
        P = model.P.to(dtype)
        self.signals = torch.cat([model.reward.unsqueeze(-1), model.cost], -1).to(dtype)  # [S, A, 1+K]
        self.kernel = torch.cat([P, self.signals], -1)  # [S, A, S + 1 + K]
        self.P_flat = P.reshape(S * A, S)
        self.rho = model.rho.to(dtype)
        self.eye = torch.eye(S, dtype=dtype)

    def __call__(self, probs: torch.Tensor, occupancy: bool = False) -> TensorDict:
        """Evaluate ``π[*B, S, A]``.

        Returns:
            A TensorDict of batch ``B`` with ``v_reward [*B, S]``, ``v_cost [*B, S, K]``, ``q_reward [*B, S, A]``,
            ``q_cost [*B, S, A, K]``, ``j_reward [*B]``, ``j_cost [*B, K]`` and, with ``occupancy``, the
            normalised discounted state occupancy ``state_occupancy = (1 − γ) ρᵀ (I − γ P_π)⁻¹`` (sums to 1).
        """
        model = self.model
        S, A = model.n_states, model.n_actions
        if probs.shape[-2:] != (S, A):
            raise ValueError(f"probs must end in (S, A) = {(S, A)}, got shape {tuple(probs.shape)}.")
        batch = probs.shape[:-2]
        # Σ_a π(a|s) [P(·|s, a), r(s, a), c(s, a)] for every s at once: one bmm over the state dim.
        mixed = torch.bmm(probs.reshape(-1, S, A).transpose(0, 1), self.kernel).transpose(0, 1)
        system = self.eye - model.gamma * mixed[..., :S]
        V = torch.linalg.solve(system, mixed[..., S:])  # [B, S, 1+K]
        Q = self.signals + model.gamma * (self.P_flat @ V).reshape(-1, S, A, V.shape[-1])
        J = (self.rho @ V).reshape(*batch, -1)
        V, Q = V.reshape(*batch, S, -1), Q.reshape(*batch, S, A, -1)
        out = values_by_signal(Q, V, J, batch)
        if occupancy:
            rho = self.rho.expand(system.shape[0], S).unsqueeze(-1)
            d = torch.linalg.solve(system.transpose(-1, -2), rho).squeeze(-1)
            out.set("state_occupancy", ((1.0 - model.gamma) * d).reshape(*batch, S))
        return out


def values_by_signal(q: torch.Tensor, v: torch.Tensor, j: torch.Tensor, batch: tuple[int, ...]) -> TensorDict:
    """``Q [*B, S, A, 1+K]``, ``V [*B, S, 1+K]``, ``J [*B, 1+K]`` (the reward first, then each constraint) as the
    estimators' TensorDict: ``q_reward, q_cost, v_reward, v_cost, j_reward, j_cost``."""
    return TensorDict(
        q_reward=q[..., 0],
        q_cost=q[..., 1:],
        v_reward=v[..., 0],
        v_cost=v[..., 1:],
        j_reward=j[..., 0],
        j_cost=j[..., 1:],
        batch_size=batch,
    )


def evaluate_policies(model: TabularCMDP, probs: torch.Tensor, occupancy: bool = False) -> TensorDict:
    """One-off exact evaluation of ``π[*B, S, A]`` (see :class:`PolicyEvaluator`)."""
    return PolicyEvaluator(model, probs.dtype)(probs, occupancy=occupancy)
