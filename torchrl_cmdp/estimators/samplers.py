"""Transition samplers for model-free estimation (docs/reference.md §3).

Both samplers emit the same TensorDict layout, batch ``[*B, N]`` (``B`` independent problems, ``N`` samples
each), in TorchRL's conventions::

    observation, action,
    ("next", "observation"), ("next", "action")      # a' ~ π_t(·|s'), for SARSA targets
    ("next", "reward"), ("next", "cost")             # r(s, a) [.., 1] and c(s, a) [.., K]
    ("next", "done"), ("next", "terminated"), ("next", "truncated")

* :class:`GenerativeSampler` — uniform ``(s, a)``, ``s' ~ P``, ``a' ~ π_t`` — is what the reference code does.
* :class:`CollectorSampler` runs ``π_t`` with a TorchRL :class:`~torchrl.collectors.Collector` on a batched
  :class:`~torchrl_cmdp.envs.TabularCMDPEnv`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector

from torchrl_cmdp.envs.tabular import TabularCMDP, TabularCMDPEnv
from torchrl_cmdp.modules.policies import TabularSoftmaxPolicy, make_tabular_actor


class InverseCDFTable:
    """Samples rows of a categorical table ``p[R, M]`` by inverse CDF over each row's support only.

    The support of every row is padded to the longest one (``M' ≤ M``), so sparse rows (a deterministic
    transition has one entry) cost one look-up and dense rows ``M' − 1`` comparisons.
    """

    def __init__(self, probs: torch.Tensor) -> None:
        probs = probs.reshape(-1, probs.shape[-1]).to(torch.float64)
        width = int((probs > 0).sum(-1).max())
        order = torch.argsort((probs > 0).to(torch.int8), dim=-1, descending=True, stable=True)[:, :width]
        support_probs = probs.gather(1, order)
        cdf = support_probs.cumsum(-1)
        cdf[:, -1] = float("inf")  # the last support entry takes any u, whatever cumsum's rounding
        self.support = order.reshape(-1).numpy()
        self.width = width
        self.cdf = cdf[:, :-1].contiguous().numpy()  # interior boundaries [R, M' − 1]

    @property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, int]:
        """``(support, cdf, width)``, as the compiled loops take them."""
        return self.support, self.cdf, self.width

    def sample(self, rows: torch.Tensor, uniform: torch.Tensor) -> torch.Tensor:
        """Column indices drawn from ``rows`` (any shape) given matching ``uniform`` draws in [0, 1)."""
        from torchrl_cmdp.estimators import kernels  # compiled by numba: imported where it runs (~0.6 s)

        flat = kernels.draw_columns(self.arrays, rows.reshape(-1).numpy(), uniform.reshape(-1).numpy())
        return torch.from_numpy(flat).reshape(rows.shape)


class GenerativeSampler:
    """The reference code's generative model: i.i.d. ``(s, a) ~ U(S × A)``, ``s' ~ P(·|s, a)``, ``a' ~ π_t(·|s')``.

    Each batch entry draws from its own generator seeded with its run seed, so an entry's samples do not
    depend on the rest of the batch (a batched sweep gives the same numbers as single runs).

    Args:
        model: the CMDP (``P``, ``r``, ``c``).
        seeds: one seed per batch entry.
    """

    def __init__(self, model: TabularCMDP, seeds: Sequence[int]) -> None:
        self.model = model
        S, A = model.n_states, model.n_actions
        self.transitions = InverseCDFTable(model.P.reshape(S * A, S))
        self.signals = torch.cat([model.reward.unsqueeze(-1), model.cost], -1).reshape(S * A, -1)
        self.generators = [torch.Generator().manual_seed(int(s) + 7919) for s in seeds]

    @property
    def batch_size(self) -> int:
        return len(self.generators)

    def state_dict(self) -> dict[str, list[torch.Tensor]]:
        """The random streams' states (a checkpoint resumes them exactly)."""
        return {"generators": [g.get_state() for g in self.generators]}

    def load_state_dict(self, state: dict[str, list[torch.Tensor]]) -> None:
        if len(state["generators"]) != len(self.generators):
            raise ValueError(
                f"the state holds {len(state['generators'])} streams, this sampler {len(self.generators)}."
            )
        for g, value in zip(self.generators, state["generators"], strict=True):
            g.set_state(value)

    def draw(self, n: int, entries: range | None = None) -> torch.Tensor:
        """The next ``n`` samples' draws of every entry (or of ``entries``), ``u[B, 3, n]``, float32 (2^-24 resolution).

        ``u[b, 0]`` picks ``(s, a)``, ``u[b, 1]`` ``s'`` and ``u[b, 2]`` ``a'`` (:meth:`sample` decodes them).
        """
        generators = self.generators if entries is None else [self.generators[b] for b in entries]
        u = torch.empty(len(generators), 3, n)
        for g, out in zip(generators, u, strict=True):
            torch.rand(3, n, generator=g, out=out)
        return u

    def policy_table(self, probs: torch.Tensor) -> InverseCDFTable:
        """The inverse-CDF table of ``π_t(·|s)``, rows ``b·|S| + s``; checks ``probs``' shape ``[B, S, A]``."""
        shape = (self.batch_size, self.model.n_states, self.model.n_actions)
        if probs.shape != shape:
            raise ValueError(f"probs must have shape {shape}, got {tuple(probs.shape)}.")
        return InverseCDFTable(probs)

    def sample(self, probs: torch.Tensor, n: int) -> TensorDict:
        """``n`` transitions per batch entry under the policies ``probs[B, S, A]``; TensorDict ``[B, n]``."""
        S, A = self.model.n_states, self.model.n_actions
        policy = self.policy_table(probs)
        from torchrl_cmdp.estimators import kernels

        pair, nxt = kernels.decode_generative(self.draw(n).numpy(), S, A, self.transitions.arrays, policy.arrays)
        pair, nxt = torch.from_numpy(pair), torch.from_numpy(nxt)
        signals = self.signals[pair]
        batch = [self.batch_size, n]
        return _transitions(pair // A, pair % A, nxt // A, nxt % A, signals[..., :1], signals[..., 1:], batch)


class CollectorSampler:
    """On-policy samples: a TorchRL ``Collector`` runs ``π_t`` on a batched tabular environment.

    Each call runs the policies it is given, ``probs``, and returns the next ``n`` consecutive transitions per
    batch entry, with ``("next", "action")`` drawn from ``π_t(·|s')``.

    Args:
        env: a batched :class:`~torchrl_cmdp.envs.TabularCMDPEnv` (``batch_size = [B]``).
        policy: the batched tabular policy being trained (its batch shape and initial logits).
    """

    def __init__(self, env: TabularCMDPEnv, policy: TabularSoftmaxPolicy) -> None:
        if env.batch_size != policy.batch_shape:
            raise ValueError(f"env batch {tuple(env.batch_size)} != policy batch {tuple(policy.batch_shape)}.")
        self.env = env
        # the behaviour policy is set from the probabilities each call is given (a diverged entry's are
        # already replaced by the trainer), not read from the policy being trained
        self.behaviour = TabularSoftmaxPolicy(policy.logits.detach().clone())
        self.actor = make_tabular_actor(self.behaviour)
        self._collector: Collector | None = None
        self._frames = 0

    def sample(self, probs: torch.Tensor, n: int) -> TensorDict:
        """The next ``n`` transitions per batch entry under ``probs[B, S, A]``; TensorDict ``[B, n]``."""
        B = self.env.batch_size.numel()
        self.behaviour.set_probs_(probs)
        if self._collector is None or self._frames != n:
            if self._collector is not None:
                self._collector.shutdown()
            self._collector = Collector(
                self.env,
                self.actor,
                frames_per_batch=B * n,
                total_frames=-1,
                auto_register_policy_transforms=False,
                track_traj_ids=False,
            )
            self._iterator, self._frames = iter(self._collector), n
        with torch.no_grad():
            batch = next(self._iterator)
            state, action = batch["observation"], batch["action"]
            next_state = batch["next", "observation"]
            next_action = self.actor(TensorDict(observation=next_state, batch_size=batch.shape))["action"]
        reward, cost = batch["next", "reward"].double(), batch["next", "cost"].double()
        return _transitions(state, action, next_state, next_action, reward, cost, [B, n])

    def shutdown(self) -> None:
        if self._collector is not None:
            self._collector.shutdown()
            self._collector = None


def _transitions(state, action, next_state, next_action, reward, cost, batch_size) -> TensorDict:
    done = torch.zeros(*batch_size, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": state,
            "action": action,
            "next": TensorDict(
                observation=next_state,
                action=next_action,
                reward=reward,
                cost=cost,
                done=done,
                terminated=done.clone(),
                truncated=done.clone(),
                batch_size=batch_size,
            ),
        },
        batch_size=batch_size,
    )
