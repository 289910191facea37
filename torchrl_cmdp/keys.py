"""``_AcceptedKeys``/``set_keys`` for modules that are not ``LossModule``s (TorchRL's key convention)."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn


class _KeysMixin:
    """``_AcceptedKeys``, :meth:`set_keys` and distinct ``in_keys``/``out_keys`` (TorchRL's key convention).

    The fields named in ``_output_fields`` are what a module writes (``out_keys``); every other field is read
    (``in_keys``), so the two lists never overlap.
    """

    @dataclass
    class _AcceptedKeys:
        pass

    _output_fields: tuple[str, ...] = ()
    tensor_keys: _AcceptedKeys

    def set_keys(self, **kwargs: NestedKey | None) -> None:
        """Rename keys, e.g. ``module.set_keys(q_value="lagrangian_q")``; ``None`` restores the default."""
        fields = self._AcceptedKeys.__dataclass_fields__
        for name, value in kwargs.items():
            if name not in fields:
                raise ValueError(f"{name} is not an accepted tensordict key. Accepted keys are: {list(fields)}.")
            setattr(self.tensor_keys, name, getattr(self._AcceptedKeys(), name) if value is None else value)

    @property
    def in_keys(self) -> list[NestedKey]:
        fields = self._AcceptedKeys.__dataclass_fields__
        return [getattr(self.tensor_keys, f) for f in fields if f not in self._output_fields]

    @property
    def out_keys(self) -> list[NestedKey]:
        return [getattr(self.tensor_keys, f) for f in self._output_fields]


class KeyedModule(_KeysMixin, nn.Module):
    """An ``nn.Module`` whose tensor keys are declared in ``_AcceptedKeys`` and renamed with :meth:`set_keys`."""

    def __init__(self) -> None:
        super().__init__()
        self.tensor_keys = self._AcceptedKeys()


class KeyedTensorDictModule(_KeysMixin, TensorDictModuleBase):
    """A ``TensorDictModuleBase`` whose keys are declared in ``_AcceptedKeys`` and renamed with :meth:`set_keys`."""

    def __init__(self) -> None:
        super().__init__()
        self.tensor_keys = self._AcceptedKeys()


class Keyed(_KeysMixin):
    """A plain object (not a module) whose tensor keys are declared in ``_AcceptedKeys``, e.g. a closed-form step."""

    def __init__(self) -> None:
        self.tensor_keys = self._AcceptedKeys()
