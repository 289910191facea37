"""An exact memo of per-row recursion state, keyed by the active features of a row (used by ReplayedPolicy)."""

from __future__ import annotations

from collections.abc import Callable

import torch

from torchrl_cmdp.utils import check_count

State = tuple[torch.Tensor, ...]


class FeatureRowMemo:
    """``(problem, active-feature row) → state`` for rows whose outputs depend on nothing else.

    A replayed linear policy (docs/reference.md §5.2, §5.3) is a function of a state's active tile indices only, so
    two states
    with the same indices have the same recursion state at every iteration. The memo keeps that state for each
    distinct row seen so far; :meth:`map_` advances all of them when the history grows, so a query costs one
    step per iteration instead of a replay of the whole history. Look-ups compare the stored rows, so a hash
    collision is a miss, never a wrong answer.

    Args:
        n_columns: length of a row (e.g. ``A · n_tilings``).
        capacity: the most rows kept; beyond it new rows are computed but not stored (0 disables the memo).
    """

    def __init__(self, n_columns: int, capacity: int = 1_000_000) -> None:
        self.n_columns, self.capacity = int(n_columns), check_count(capacity, "memo capacity", minimum=0)
        # fixed multipliers small enough that Σ (value mod 2^18) · multiplier never overflows int64
        bits = 62 - 18 - (self.n_columns + 1).bit_length()
        generator = torch.Generator().manual_seed(0x5EED)
        self._multipliers = torch.randint(1, 2**bits, (self.n_columns + 1,), generator=generator)
        self.clear()

    def clear(self) -> None:
        self._slots: dict[int, int] = {}
        self._size = 0
        self._problems = torch.zeros(0, dtype=torch.long)
        self._rows = torch.zeros(0, self.n_columns, dtype=torch.long)
        self._state: State = ()

    def __len__(self) -> int:
        return self._size

    def _keys(self, problem: torch.Tensor, rows: torch.Tensor) -> list[int]:
        keyed = torch.cat([problem.unsqueeze(-1), rows], -1) % 262_139  # a prime < 2^18
        return (keyed * self._multipliers).sum(-1).tolist()

    def lookup(self, problem: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """Slots of the stored rows, ``-1`` where ``(problem, row)`` is not stored. ``problem[M]``, ``rows[M, C]``."""
        if not self._slots:
            return torch.full(problem.shape, -1, dtype=torch.long)
        slots = torch.tensor([self._slots.get(k, -1) for k in self._keys(problem, rows)], dtype=torch.long)
        found = slots >= 0
        if found.any():
            same = (self._rows[slots[found]] == rows[found]).all(-1) & (self._problems[slots[found]] == problem[found])
            slots[found.nonzero().squeeze(-1)[~same]] = -1
        return slots

    def insert(self, problem: torch.Tensor, rows: torch.Tensor, state: State) -> None:
        """Store distinct new ``rows`` with their ``state`` (tensors with leading dim ``M``), up to the capacity."""
        room = self.capacity - len(self)
        if room <= 0:
            return
        keys = self._keys(problem, rows)[:room]
        fresh, seen = [], set()
        for i, key in enumerate(keys):
            if key not in self._slots and key not in seen:  # a colliding key stays out of the memo
                fresh.append(i)
                seen.add(key)
        if not fresh:
            return
        pick = torch.tensor(fresh, dtype=torch.long)
        start, stop = self._size, self._size + len(fresh)
        self._slots.update({keys[i]: start + j for j, i in enumerate(fresh)})
        if not self._state:
            self._state = tuple(s.new_zeros(0, *s.shape[1:]) for s in state)
        if stop > self._rows.shape[0]:  # grow geometrically: amortised O(1) per row
            grown = max(stop, 2 * self._rows.shape[0], 1024)
            self._problems, self._rows = _grow(self._problems, grown), _grow(self._rows, grown)
            self._state = tuple(_grow(s, grown) for s in self._state)
        self._problems[start:stop] = problem[pick]
        self._rows[start:stop] = rows[pick]
        for stored, new in zip(self._state, state, strict=True):
            stored[start:stop] = new[pick]
        self._size = stop

    def gather(self, slots: torch.Tensor) -> State:
        return tuple(s[slots] for s in self._state)

    def map_(self, fn: Callable[[torch.Tensor, torch.Tensor, State], State]) -> None:
        """``state ← fn(problems, rows, state)`` for every stored row."""
        n = self._size
        if n:
            for stored, new in zip(
                self._state, fn(self._problems[:n], self._rows[:n], self.gather(slice(0, n))), strict=True
            ):
                stored[:n] = new


def _grow(tensor: torch.Tensor, rows: int) -> torch.Tensor:
    """``tensor`` with its leading dim enlarged to ``rows`` (new rows zero)."""
    out = tensor.new_zeros(rows, *tensor.shape[1:])
    out[: tensor.shape[0]] = tensor
    return out
