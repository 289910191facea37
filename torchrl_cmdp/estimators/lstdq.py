"""LSTDQ for binary (tile) features, reward and every constraint at once (Lagoudakis & Parr 2003; docs/reference.md
§3)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from torchrl_cmdp.keys import KeyedModule
from torchrl_cmdp.utils import as_hyperparameter


class LSTDQEstimator(KeyedModule):
    """``A w = b`` with ``A = Σ_i φ_i (φ_i − γ φ'_i)ᵀ`` and ``b = Σ_i φ_i [r_i, c_{1,i}, …]`` (docs/reference.md §3).

    ``φ_i = φ(s_i, a_i)``, ``φ'_i = φ(s'_i, a'_i)`` with ``a'_i`` the next action taken; ``Q̂_k(s, a) = φ(s, a)ᵀ w_k``.

    * ``ridge = 0`` (default, the reference code): the exact solution when ``A`` has full rank, else the minimum-norm
      least-squares solution (SVD-based ``gelsd``, as ``scipy.linalg.lstsq``).
      ``rcond`` is the relative cut-off below which singular values count as zero (``None``: machine precision
      times the size, scipy's and torch's default); rounding can leave a null direction just above it.
    * ``ridge > 0``: ``(A + ridge·I) w = b``.

    Features that no sample touches have zero rows and columns in ``A``; the minimum-norm solution gives them
    weight 0, so the system is solved on the touched features only (a few hundred of the 4096 on CartPole),
    which is what makes it fast. Samples carry a ``mask`` so that problems with different sample counts share
    one padded batch.

    Input keys (``_AcceptedKeys``): ``features`` ``[B, N, n_tilings]`` (active indices of ``φ(s, a)``),
    ``next_features``, ``reward`` ``[B, N, 1]``, ``cost`` ``[B, N, K]``, ``mask`` ``[B, N]``.
    Output: a TensorDict ``[B]`` with ``weights`` ``[B, d, 1 + K]`` (reward first, then each constraint).
    """

    @dataclass
    class _AcceptedKeys:
        features: NestedKey = "features"
        next_features: NestedKey = "next_features"
        reward: NestedKey = ("next", "reward")
        cost: NestedKey = ("next", "cost")
        mask: NestedKey = "mask"
        weights: NestedKey = "weights"

    _output_fields = ("weights",)

    def __init__(self, n_features: int, gamma: float, ridge: float = 0.0, rcond: float | None = None) -> None:
        super().__init__()
        self.rcond = rcond
        self.n_features = int(n_features)
        self.gamma = float(as_hyperparameter(gamma, "gamma", high=1.0))
        self.ridge = float(as_hyperparameter(ridge, "ridge", low=0.0, low_inclusive=True))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        phi, phi_next = tensordict.get(keys.features), tensordict.get(keys.next_features)
        signals = torch.cat([tensordict.get(keys.reward), tensordict.get(keys.cost)], -1).to(torch.float64)
        mask = tensordict.get(keys.mask)
        B = phi.shape[0]
        weights = torch.zeros(B, self.n_features, signals.shape[-1], dtype=torch.float64)
        for b in range(B):
            keep = mask[b]
            weights[b] = self.solve(phi[b][keep], phi_next[b][keep], signals[b][keep])
        return TensorDict({keys.weights: weights}, batch_size=[B])

    def solve(self, phi: torch.Tensor, phi_next: torch.Tensor, signals: torch.Tensor) -> torch.Tensor:
        """Weights ``[d, 1+K]`` from one problem's samples (``phi[N, T]`` index lists, ``signals[N, 1+K]``)."""
        w = torch.zeros(self.n_features, signals.shape[-1], dtype=torch.float64)
        if phi.shape[0] == 0:
            return w
        active, inverse = torch.unique(torch.cat([phi, phi_next]), return_inverse=True)
        local, local_next = inverse[: phi.shape[0]], inverse[phi.shape[0] :]
        n, T = active.numel(), phi.shape[1]
        rows = local.unsqueeze(-1).expand(-1, T, T)  # A[φ_i, φ_i] += 1, A[φ_i, φ'_i] −= γ
        A = torch.zeros(n * n, dtype=torch.float64)
        A.index_add_(0, (rows * n + local.unsqueeze(1)).reshape(-1), torch.ones(rows.numel(), dtype=torch.float64))
        A.index_add_(
            0,
            (rows * n + local_next.unsqueeze(1)).reshape(-1),
            torch.full((rows.numel(),), -self.gamma, dtype=torch.float64),
        )
        A = A.reshape(n, n)
        rhs = torch.zeros(n, signals.shape[-1], dtype=torch.float64)
        rhs.index_add_(0, local.reshape(-1), signals.repeat_interleave(T, 0))
        if self.ridge > 0:
            w[active] = torch.linalg.solve(A + self.ridge * torch.eye(n, dtype=torch.float64), rhs)
        else:
            w[active] = torch.linalg.lstsq(A, rhs, rcond=self.rcond, driver="gelsd").solution
        return w
