"""A ``TensorDictModule`` for modules whose outputs are tensors, without tensordict's per-output conversion
(docs/neural.md §speed)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey


class TensorOutputModule(TensorDictModule):
    """A ``TensorDictModule`` that writes its module's tensor outputs to ``out_keys`` as they are.

    tensordict 0.14.3's ``TensorDictModule`` passes every output through ``TensorDict.from_any``, which for a plain
    tensor calls ``importlib.util.find_spec("pandas")`` — a search of ``sys.path`` — each time: 0.2–0.5 ms per call
    in a recipe's process (``benchmarks/results/module_calls.md``), against about 2.7 ms for a whole locomotion
    collector step of 24 envs (docs/neural.md §speed). The outputs and where they go are ``TensorDictModule``'s
    (``inplace`` included); an output that is not a tensor takes its path.
    """

    def _write_to_tensordict(
        self,
        tensordict: TensorDictBase,
        tensors: Sequence[torch.Tensor],
        tensordict_out: TensorDictBase | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> TensorDictBase:
        out_keys = self.out_keys_source if out_keys is None else out_keys
        if len(tensors) != len(out_keys) or not all(isinstance(t, torch.Tensor) for t in tensors):
            return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)
        if tensordict_out is None:
            if self.inplace is True:
                tensordict_out = tensordict
            else:
                tensordict_out = tensordict.empty() if self.inplace == "empty" else TensorDict()
        for key, tensor in zip(out_keys, tensors, strict=True):
            if key != "_":
                tensordict_out.set(key, tensor)
        return tensordict_out
