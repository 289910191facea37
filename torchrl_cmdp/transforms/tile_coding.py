"""Hashed tile coding of (state, action) pairs, vectorised (docs/reference.md §4; Sutton's tiles3).

Each ``(s, a)`` activates one tile in each of ``n_tilings`` tilings, i.e. ``n_tilings`` binary features out of
``table_size``. The tilings are tiles3's: the state is scaled ``f_i = s_i · tiles / (high_i − low_i)`` (no
offset by ``low``), quantised ``q_i = ⌊f_i · n_tilings⌋``, and tiling ``t`` has coordinates
``(q_i + t·(2i + 1)) // n_tilings`` (tiles3's asymmetric offsets), with the action appended.

**Relation to tiles3.** tiles3 maps each coordinate tuple to a table entry in order of first occurrence
(an index hash table, IHT) and hashes only once the table is full, so its indices depend on the order the
states were seen. Here each tiling owns a block of ``table_size / n_tilings`` entries and the coordinates are
hashed into it with a fixed integer hash: the same ``(s, a)`` gets the same indices in every process and
batch, each ``(s, a)`` has exactly ``n_tilings`` distinct active features, and (as in tiles3 once its table
fills) different tiles of a tiling may share an entry.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import Transform

from torchrl_cmdp.utils import check_count

#: The reference code's CartPole bounds for x, ẋ, θ, θ̇ (docs/reference.md §4).
CARTPOLE_BOUNDS = ((-4.8, 4.8), (-3.0, 3.0), (-0.25, 0.25), (-3.0, 3.0))

_PRIME = 2_147_483_629  # < 2^31, so every product below fits in int64
_MULTIPLIER = 1_000_003
_SHIFT = 1 << 20  # makes coordinates non-negative before hashing


class TileCoder(nn.Module):
    """``(observation[..., D], action) -> active feature indices[..., n_tilings]`` (or ``[..., A, n_tilings]``).

    Args:
        bounds: ``(low, high)`` per state dimension.
        n_actions: number of discrete actions (hashed into the coordinates).
        n_tilings: tilings (the reference code: 8).
        tiles: tiles per dimension (the reference code: 4).
        table_size: feature count, a multiple of ``n_tilings`` (the reference code: 4096).
    """

    def __init__(
        self,
        bounds: Sequence[tuple[float, float]] = CARTPOLE_BOUNDS,
        n_actions: int = 2,
        n_tilings: int = 8,
        tiles: int = 4,
        table_size: int = 4096,
    ) -> None:
        super().__init__()
        for name, value in (
            ("n_tilings", n_tilings),
            ("tiles", tiles),
            ("n_actions", n_actions),
            ("table_size", table_size),
        ):
            check_count(value, name)
        if table_size % n_tilings:
            raise ValueError(f"table_size ({table_size}) must be a multiple of n_tilings ({n_tilings}).")
        widths = torch.tensor([high - low for low, high in bounds], dtype=torch.float64)
        if (widths <= 0).any():
            raise ValueError(f"every bound needs low < high, got {list(bounds)}.")
        self.n_actions, self.n_tilings, self.table_size = n_actions, n_tilings, table_size
        self.block = table_size // n_tilings
        self.register_buffer("scale", tiles / widths)
        t = torch.arange(n_tilings).unsqueeze(-1)
        self.register_buffer("offsets", t * (2 * torch.arange(len(bounds)) + 1))  # [n_tilings, D]
        # Horner's rule h ← (h·M + c + S) mod P over the D coordinates is Σ_i (c_i + S)·(M^{D−1−i} mod P) mod P;
        # every term is < 2^52, so the sum is exact in int64 and one reduction suffices
        powers = [pow(_MULTIPLIER, len(bounds) - 1 - i, _PRIME) for i in range(len(bounds))]
        self.register_buffer("powers", torch.tensor(powers, dtype=torch.long))
        self.register_buffer("block_starts", torch.arange(n_tilings) * self.block)

    @property
    def n_features(self) -> int:
        return self.table_size

    def forward(self, observation: torch.Tensor, action: torch.Tensor | None = None) -> torch.Tensor:
        q = torch.floor(observation.to(torch.float64) * self.scale * self.n_tilings).long()  # [..., D]
        coords = torch.div(q.unsqueeze(-2) + self.offsets, self.n_tilings, rounding_mode="floor")  # [..., T, D]
        h = ((coords + _SHIFT) * self.powers).sum(-1) % _PRIME  # [..., T]
        if action is None:
            actions = torch.arange(self.n_actions, device=h.device).view(*([1] * (h.ndim - 1)), -1, 1)
            h = h.unsqueeze(-2)  # [..., 1, T]
        else:
            actions = action.long().unsqueeze(-1)  # [..., 1]
        h = (h * _MULTIPLIER + actions + _SHIFT) % _PRIME
        h = (h * 2_654_435_761) % _PRIME  # final mix
        return self.block_starts + h % self.block


class TileCoding(Transform):
    """Writes the active tile indices of every action, ``[..., A, n_tilings]``, next to the observation.

    At reset and after every step; the key is added to the observation spec.
    """

    def __init__(
        self, coder: TileCoder | None = None, in_key: NestedKey = "observation", out_key: NestedKey = "tile_indices"
    ) -> None:
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.coder = coder or TileCoder()

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], self.coder(tensordict.get(self.in_keys[0])))
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        c = self.coder
        observation_spec[self.out_keys[0]] = Bounded(
            0,
            c.table_size - 1,
            shape=(*observation_spec.shape, c.n_actions, c.n_tilings),
            dtype=torch.int64,
            device=observation_spec.device,
        )
        return observation_spec
