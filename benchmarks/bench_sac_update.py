"""Milliseconds per SAC-Lagrangian gradient step, per seed, for 1, 3 and 8 seeds batched and several network sizes
(issue #44's compute target: ≤ 40 min of training per seed per 10⁶ steps at one update per step).

python benchmarks/bench_sac_update.py                         # HalfCheetah's sizes (17 / 6, one cost), batch 256
python benchmarks/bench_sac_update.py --seeds 3 --cells 256   # one configuration
python benchmarks/bench_sac_update.py --breakdown --seeds 3 --cells 64 --steps 2000   # one update, part by part
python benchmarks/bench_sac_update.py --replay-storage        # the replay storage: TorchRL's or the per-seed one
python benchmarks/bench_sac_update.py --plain                 # the same arithmetic on plain tensors (the floor)
python benchmarks/bench_sac_update.py --optimizer             # the critics' Adam step: ProblemAdam or torch's

Each configuration fills the buffer with random transitions, warms up, then times ``--steps`` updates of
``ReplayUpdate`` (critics, actor every ``policy_delay`` steps, SoftUpdate), one thread. Prints ms per update (all
seeds), ms per update per seed, and the minutes per seed per 10⁶ updates; writes ``benchmarks/results/sac_update.md``.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from torchrl_cmdp.algorithms.neural import make_optimizer  # noqa: E402
from torchrl_cmdp.constraints import Constraint, ConstraintSet  # noqa: E402
from torchrl_cmdp.data import make_replay_buffer  # noqa: E402
from torchrl_cmdp.modules.networks import make_actor, make_qvalue  # noqa: E402
from torchrl_cmdp.modules.sampling import ProblemNoise  # noqa: E402
from torchrl_cmdp.objectives.sac_lagrangian import SACLagrangianLoss  # noqa: E402
from torchrl_cmdp.optim.per_seed import PerSeedStep  # noqa: E402
from torchrl_cmdp.updates.off_policy import ReplayUpdate  # noqa: E402


def make_update(
    n_seeds: int,
    cells: int,
    obs_dim: int,
    act_dim: int,
    batch: int,
    compiled: bool = False,
    storage: type | None = None,
) -> ReplayUpdate:
    """The update of ``n_seeds`` seeds on a buffer of 20 000 random transitions; ``storage``: the buffer's storage
    class in place of the library's (``make_replay_buffer``'s ``PerSeedStorage``)."""
    seeds = list(range(1, n_seeds + 1))
    spec = Bounded(-torch.ones(n_seeds, 1, act_dim), torch.ones(n_seeds, 1, act_dim), shape=(n_seeds, 1, act_dim))
    net = {"num_cells": [cells, cells], "activation": "relu", "seeds": seeds}
    actor = make_actor(obs_dim, spec, distribution="tanh_normal", init_std=1.0, **net)
    q = make_qvalue(obs_dim, act_dim, 1, "state_action_value", members=2, stream=1, **net)
    qc = make_qvalue(obs_dim, act_dim, 1, "cost_action_value", members=2, stream=2, **net)
    if compiled:  # inductor on the networks' MLPs (the loss's glue stays eager)
        for critic in (q, qc):
            critic.module.net = torch.compile(critic.module.net, dynamic=False)
        mlp = actor.module[0].module[0]
        actor.module[0].module[0] = torch.compile(mlp, dynamic=False)
    constraints = ConstraintSet([Constraint(25.0, "cost", "velocity")])
    loss = SACLagrangianLoss(actor, q, qc, constraints, gamma=0.99, noise=ProblemNoise(n_seeds))
    replay = make_replay_buffer(100_000, n_seeds, batch)
    if storage is not None:
        replay = TensorDictReplayBuffer(storage=storage(100_000), sampler=replay.sampler, batch_size=batch)

    def step(params, lr):
        return PerSeedStep(make_optimizer("adam", params, {"lr": lr}, 1), 40.0, 1)

    update = ReplayUpdate(
        loss, replay, step(loss.actor_parameters(), 3e-4), step(loss.critic_parameters(), 3e-4), None, tau=0.005,
        policy_delay=2,
    )  # fmt: skip
    n = 20_000
    g = torch.Generator().manual_seed(0)
    elements = TensorDict(
        observation=torch.randn(n, n_seeds, obs_dim, generator=g),
        action=torch.rand(n, n_seeds, act_dim, generator=g) * 2 - 1,
        next=TensorDict(
            observation=torch.randn(n, n_seeds, obs_dim, generator=g),
            reward=torch.randn(n, n_seeds, 1, generator=g),
            cost=torch.rand(n, n_seeds, 1, generator=g),
            terminated=torch.zeros(n, n_seeds, 1, dtype=torch.bool),
            batch_size=[n, n_seeds],
        ),
        batch_size=[n, n_seeds],
    )
    replay.extend(elements)
    update.seed_problems(seeds)
    return update


def warmed_up(update: ReplayUpdate, n_seeds: int) -> torch.Tensor:
    """Start an iteration of ``update`` with no seed isolated and take 20 warm-up steps; returns the ``λ [P, 1]``
    (0.5) its timed steps take."""
    lam = torch.full((n_seeds, 1), 0.5, dtype=torch.float64)
    update.start(torch.zeros(n_seeds, dtype=torch.bool))
    update.step(20, lam)
    return lam


def time_updates(update: ReplayUpdate, n_seeds: int, steps: int) -> float:
    """Seconds per update (all seeds)."""
    lam = warmed_up(update, n_seeds)
    tic = time.perf_counter()
    update.step(steps, lam)
    return (time.perf_counter() - tic) / steps


def breakdown(n_seeds: int, cells: int, batch: int, steps: int) -> list[str]:
    """Where one update's time goes: ``ReplayUpdate.step`` as it runs, with each part it calls (the replay sample,
    the two losses, the two per-seed steps and their Adam steps, the masks, ``SoftUpdate``, the records) wrapped in a
    timer on its instance; the rest of ``step`` is "the loop itself"."""
    update = make_update(n_seeds, cells, 17, 6, batch)
    lam = warmed_up(update, n_seeds)
    seconds: dict[str, float] = {}

    def timed(owner: object, attribute: str, part: str) -> None:
        call = getattr(owner, attribute)

        def wrapper(*args, **kwargs):
            tic = time.perf_counter()
            try:
                return call(*args, **kwargs)
            finally:
                seconds[part] = seconds.get(part, 0.0) + time.perf_counter() - tic

        setattr(owner, attribute, wrapper)

    parts = [
        (update.replay, "sample", "replay sample (TorchRL's buffer on PerSeedStorage)"),
        (update.loss, "critic_losses", "critic losses (forward, targets under no_grad)"),
        (update.critic_step, "step", "critic step"),
        (update.critic_step.optimizer, "step", "critic Adam"),
        (update.loss, "actor_losses", "actor losses (forward through the fixed critics)"),
        (update.actor_step, "step", "actor step"),
        (update.actor_step.optimizer, "step", "actor Adam"),
        (update.target_update, "step", "SoftUpdate of the target critics"),
        (update.masks, "keep_finite", "finite-loss masks"),
        (update, "_record", "per-seed records"),
    ]
    for owner, attribute, part in parts:
        timed(owner, attribute, part)
    tic = time.perf_counter()
    update.step(steps, lam)
    total = time.perf_counter() - tic
    for step, adam in (("critic step", "critic Adam"), ("actor step", "actor Adam")):  # the steps without their Adam
        seconds[f"{step} (backward, per-seed clipping)"] = seconds.pop(step) - seconds[adam]
    seconds["the loop itself"] = total - sum(seconds.values())
    lines = [
        f"`python benchmarks/bench_sac_update.py --breakdown --seeds {n_seeds} --cells {cells} --steps {steps}` (one "
        f"thread; obs 17, action 6, one cost, batch {batch} per seed; each part timed on its instance inside "
        f"`ReplayUpdate.step`; {1e3 * total / steps:.2f} ms per update for the {n_seeds} seeds):\n",
        "| part | ms / update | share |",
        "|---|---|---|",
    ]
    for part, value in sorted(seconds.items(), key=lambda item: -item[1]):
        lines.append(f"| {part} | {1e3 * value / steps:.3f} | {100 * value / total:.1f} % |")
    return lines


def replay_storage(rounds: int, calls: int, cells: int, n_seeds: int, batch: int) -> list[str]:
    """The library's ``PerSeedStorage`` against TorchRL's ``LazyTensorStorage`` under the same update (the same
    seeds, elements and sampler streams): whole updates in alternating rounds (medians), then whether the two
    updates' losses and parameters agree bit for bit after the same steps."""
    from bench_module_calls import alternating_medians

    updates = [make_update(n_seeds, cells, 17, 6, batch, storage=kind) for kind in (LazyTensorStorage, None)]
    steps = [(functools.partial(update.step, 1), warmed_up(update, n_seeds)) for update in updates]
    a, b = alternating_medians(steps, rounds, calls)
    states = [update.loss.state_dict() for update in updates]
    same = all(torch.equal(states[0][key], states[1][key]) for key in states[0])
    records = [update.finish() for update in updates]
    same &= all(torch.equal(records[0][key], records[1][key]) for key in records[0])
    return [
        f"`python benchmarks/bench_sac_update.py --replay-storage` (one thread; {n_seeds} seeds, {cells}×{cells} "
        f"networks, batch {batch} per seed, 20 000 stored steps; medians of {rounds} alternating rounds of {calls} "
        "updates):\n",
        "| a whole update | TorchRL's LazyTensorStorage | PerSeedStorage | ratio | bit for bit |",
        "|---|---|---|---|---|",
        f"| ms per update | {a:.2f} | {b:.2f} | {a / b:.3f}× | {'yes' if same else 'no'} |",
    ]


def one_output_layer(rounds: int, calls: int, n_rows: int, batch: int) -> list[str]:
    """A candidate left (docs/off_policy.md §compute): the critics' last layer (64 → 1 output) as ``ProblemLinear``
    computes it (``baddbmm`` with the weight padded to two columns, so that one seed alone takes the batched kernel)
    against a multiply and sum over the 64 inputs: forward and backward of ``n_rows`` stacked problems (seeds ×
    members). Says whether the two agree bit for bit, then times them in alternating rounds (medians)."""
    from bench_module_calls import alternating_medians
    from torch.nn.functional import pad

    g = torch.Generator().manual_seed(0)
    x = torch.randn(n_rows, batch, 64, generator=g, requires_grad=True)
    weight = (torch.rand(n_rows, 64, 1, generator=g) - 0.5).div(4).requires_grad_(True)
    bias = torch.zeros(n_rows, 1, requires_grad=True)

    def padded() -> torch.Tensor:
        return torch.baddbmm(pad(bias, (0, 1)).unsqueeze(1), x, pad(weight, (0, 1)))[..., :1]

    def multiply_sum() -> torch.Tensor:
        return (x * weight.transpose(-2, -1)).sum(-1, keepdim=True) + bias.unsqueeze(1)

    def step(forward) -> tuple[torch.Tensor, list[torch.Tensor]]:
        for tensor in (x, weight, bias):
            tensor.grad = None
        out = forward()
        out.pow(2).sum().backward()
        return out.detach(), [tensor.grad.clone() for tensor in (x, weight, bias)]

    (o1, g1), (o2, g2) = step(padded), step(multiply_sum)
    same = torch.equal(o1, o2) and all(torch.equal(a, b) for a, b in zip(g1, g2, strict=True))
    a, b = alternating_medians([(step, padded), (step, multiply_sum)], rounds, calls)
    return [
        f"`python benchmarks/bench_sac_update.py --one-output-layer` (one thread; {n_rows} stacked problems — 3 "
        f"seeds × 2 twin members — batch {batch}, 64 → 1; medians of {rounds} alternating rounds of {calls} calls):\n",
        "| the last layer's forward + backward | baddbmm, padded to 2 columns | multiply and sum | ratio | bit for bit "
        "|",
        "|---|---|---|---|---|",
        f"| ms per call | {a:.3f} | {b:.3f} | {a / b:.2f}× | {'yes' if same else 'no'} |",
    ]


def stacked_critics(rounds: int, calls: int, cells: int, n_seeds: int, batch: int) -> list[str]:
    """A candidate left (docs/off_policy.md §compute): the reward and cost critics' forward and backward as one stack
    of their ``2 × 2`` members per seed (one batched matmul per layer for both) against a call each, as
    ``SACLagrangianLoss.critic_losses`` makes them. Checks that the two give the same outputs and gradients bit for
    bit, then times them in alternating rounds (medians)."""
    from bench_module_calls import alternating_medians
    from torch.nn.functional import pad

    from torchrl_cmdp.modules.networks import ProblemLinear

    seeds = list(range(1, n_seeds + 1))
    net = {"num_cells": [cells, cells], "activation": "relu", "seeds": seeds}
    critics = [make_qvalue(17, 6, 1, key, members=2, stream=i + 1, **net).module for i, key in enumerate("qc")]
    g = torch.Generator().manual_seed(0)
    obs, act = torch.randn(n_seeds, batch, 17, generator=g), torch.rand(n_seeds, batch, 6, generator=g)
    target = torch.randn(n_seeds, batch, 1, 1, generator=g)
    parameters = [p for critic in critics for p in critic.parameters()]

    def apart() -> list[torch.Tensor]:
        return [critic(obs, act) for critic in critics]

    def stacked() -> list[torch.Tensor]:
        members = 2 * len(critics)  # the seeds' members of both critics, seed-major: [P · 2 · 2, B, in]
        x = torch.cat([obs, act], -1)
        h = x.unsqueeze(1).expand(n_seeds, members, *x.shape[1:]).reshape(n_seeds * members, *x.shape[1:])
        for layers in zip(*(critic.net for critic in critics), strict=True):
            if not isinstance(layers[0], ProblemLinear):
                h = layers[0](h)
                continue
            shape = layers[0].weight.shape[-2:]
            w = torch.cat([la.weight.reshape(n_seeds, 2, *shape) for la in layers], 1).reshape(-1, *shape)
            b = torch.cat([la.bias.reshape(n_seeds, 2, -1) for la in layers], 1).reshape(n_seeds * members, -1)
            if shape[-1] == 1:  # ProblemLinear's two-column kernel for one output
                w, b = pad(w, (0, 1)), pad(b, (0, 1))
            h = torch.baddbmm(b.unsqueeze(1), h, w)[..., : shape[-1]]
        out = h.reshape(n_seeds, len(critics), 2, batch, -1)
        return [out[:, i].movedim(1, -2) for i in range(len(critics))]

    def step(forward) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        values = forward()
        for p in parameters:
            p.grad = None
        sum((v - target).pow(2).sum() for v in values).backward()
        return [v.detach() for v in values], [p.grad.clone() for p in parameters]

    (v1, g1), (v2, g2) = step(apart), step(stacked)
    same = all(torch.equal(a, b) for a, b in zip(v1 + g1, v2 + g2, strict=True))
    a, b = alternating_medians([(step, apart), (step, stacked)], rounds, calls)
    return [
        f"`python benchmarks/bench_sac_update.py --stacked-critics` (one thread; {n_seeds} seeds, {cells}×{cells} "
        f"critics, batch {batch} per seed; medians of {rounds} alternating rounds of {calls} calls):\n",
        "| the reward and cost critics' forward + backward | a call each | one stacked call | ratio | bit for bit |",
        "|---|---|---|---|---|",
        f"| ms per call | {a:.3f} | {b:.3f} | {a / b:.2f}× | {'yes' if same else 'no'} |",
    ]


def plain_update(n_seeds: int, cells: int, batch: int, obs_dim: int = 17, act_dim: int = 6):
    """The floor the library's update is measured against (docs/off_policy.md §compute): the same gradient step
    written on plain tensors — the same shapes and arithmetic (the actor's ``[P]`` stacked MLP with the
    tanh-Gaussian on a biased-softplus scale, the reward and cost twin critics as ``P · 2`` stacked MLPs with the
    last layer padded to two columns, the soft target, the critics' step then every 2nd time the actor's through
    the critics held fixed, Adam with foreach, the targets' ``lerp_``) and none of the library's modules,
    TensorDicts, replay buffer, per-seed masks, clipping or records. Returns ``(step, losses_and_backward)``: a
    whole update, and its losses with their backward (what ``torch.compile`` is tried on)."""
    import math

    g = torch.Generator().manual_seed(0)
    P, M, B = n_seeds, 2, batch

    def mlp(n_in: int, n_out: int, problems: int) -> list[torch.Tensor]:
        params = []
        for a, b in ((n_in, cells), (cells, cells), (cells, n_out)):
            bound = 1.0 / math.sqrt(a)
            params.append((torch.rand(problems, a, b, generator=g) * 2 - 1).mul_(bound).requires_grad_())
            params.append((torch.rand(problems, 1, b, generator=g) * 2 - 1).mul_(bound).requires_grad_())
        return params

    def forward(params: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        for i in range(0, len(params), 2):
            x = torch.baddbmm(params[i + 1], x, params[i])
            if i + 2 < len(params):
                x = torch.relu(x)
        return x

    actor, q, qc = mlp(obs_dim, 2 * act_dim, P), mlp(obs_dim + act_dim, 2, P * M), mlp(obs_dim + act_dim, 2, P * M)
    targets = [[p.detach().clone() for p in net] for net in (q, qc)]
    shift = math.log(math.expm1(1.0 - 1e-4))  # biased_softplus_1.0: softplus(0 + shift) + 1e-4 = 1

    def critic(params: list[torch.Tensor], s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        x = torch.cat([s, a], -1).unsqueeze(1).expand(P, M, B, obs_dim + act_dim).reshape(P * M, B, -1)
        return forward(params, x)[..., :1].reshape(P, M, B, 1)

    def sample(s: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw = forward(actor, s).chunk(2, -1)
        scale = torch.nn.functional.softplus(raw + shift) + 1e-4
        u = loc + scale * noise
        squash = 2 * (math.log(2.0) - u - torch.nn.functional.softplus(-2 * u))
        log_prob = (-0.5 * noise.pow(2) - scale.log() - 0.5 * math.log(2 * math.pi) - squash).sum(-1)
        return torch.tanh(u), log_prob

    data = [
        torch.randn(P, B, obs_dim, generator=g), torch.rand(P, B, act_dim, generator=g) * 2 - 1,
        torch.randn(P, B, 1, generator=g), torch.rand(P, B, 1, generator=g), torch.randn(P, B, obs_dim, generator=g),
    ]  # fmt: skip
    noises = [torch.randn(P, B, act_dim, generator=g) for _ in range(2)]

    def critic_loss(s, a, r, c, s2, noise):
        with torch.no_grad():
            a2, log_prob2 = sample(s2, noise)
            y = r + 0.99 * (critic(targets[0], s2, a2).amin(1) - 0.2 * log_prob2.unsqueeze(-1))
            y_c = c + 0.99 * critic(targets[1], s2, a2).mean(1)
        loss_q = (critic(q, s, a) - y.unsqueeze(1)).pow(2).sum((1, 3)).mean(-1)
        loss_qc = (critic(qc, s, a) - y_c.unsqueeze(1)).pow(2).sum((1, 3)).mean(-1)
        (loss_q + loss_qc).sum().backward()

    fixed = [[p.detach() for p in net] for net in (q, qc)]  # the critics' tensors, out of the actor's graph

    def actor_loss(s, noise):
        a, log_prob = sample(s, noise)
        objective = critic(fixed[0], s, a).amin(1)[..., 0] - 0.5 * critic(fixed[1], s, a).mean(1)[..., 0]
        (-(objective - 0.2 * log_prob).mean(-1) / 1.5).sum().backward()

    critic_adam = torch.optim.Adam(q + qc, lr=3e-4, foreach=True)
    actor_adam = torch.optim.Adam(actor, lr=3e-4, foreach=True)
    count = [0]

    def step(losses=(critic_loss, actor_loss)) -> None:
        critic_adam.zero_grad(set_to_none=True)
        losses[0](*data, noises[0])
        critic_adam.step()
        count[0] += 1
        if count[0] % 2:
            return
        actor_adam.zero_grad(set_to_none=True)
        losses[1](data[0], noises[1])
        actor_adam.step()
        with torch.no_grad():
            for target, online in zip(targets, (q, qc), strict=True):
                torch._foreach_lerp_(target, [p.detach() for p in online], 0.005)

    return step, (critic_loss, actor_loss)


def plain(rounds: int, calls: int, cells: int, n_seeds: int, batch: int) -> list[str]:
    """The library's ``ReplayUpdate`` beside :func:`plain_update` eager and with its two losses (with their
    backward) ``torch.compile``'d, in alternating rounds of one process (medians); then the plain update's
    batched-matmul kernels alone (``bmm``, ``baddbmm``: their self time in ``torch.profiler``) — the arithmetic."""
    from bench_module_calls import alternating_medians
    from torch.profiler import profile

    library = make_update(n_seeds, cells, 17, 6, batch)
    lam = warmed_up(library, n_seeds)
    step, losses = plain_update(n_seeds, cells, batch)
    compiled = tuple(torch.compile(loss) for loss in losses)
    tic = time.perf_counter()
    for _ in range(2):
        step(compiled)
    compile_seconds = time.perf_counter() - tic
    a, b, c = alternating_medians(
        [(lambda n: library.step(n, lam), 1), (lambda _: step(), None), (step, compiled)], rounds, calls
    )
    with profile() as prof:
        for _ in range(calls):
            step()
    kernels = sum(e.self_cpu_time_total for e in prof.key_averages() if e.key in ("aten::bmm", "aten::baddbmm"))
    matmuls = kernels / 1e3 / calls
    return [
        f"`python benchmarks/bench_sac_update.py --plain` (one thread; {n_seeds} seeds, {cells}×{cells} networks, "
        f"obs 17, action 6, one cost, batch {batch} per seed, actor every 2nd step; medians of {rounds} alternating "
        f"rounds of {calls} updates; compiling the plain losses took {compile_seconds:.0f} s):\n",
        "| an update, all seeds | ms | ms / seed | min / seed / 10⁶ updates |",
        "|---|---|---|---|",
        *(
            f"| {name} | {ms:.2f} | {ms / n_seeds:.2f} | {ms / n_seeds * 1e3 / 60:.1f} |"
            for name, ms in (
                ("the library's `ReplayUpdate`", a),
                ("plain tensors, eager", b),
                ("plain tensors, losses `torch.compile`d", c),
                ("its batched matmuls alone (profiler self time, eager)", matmuls),
            )
        ),
    ]


def optimizer_step(rounds: int, calls: int, cells: int, n_seeds: int) -> list[str]:
    """The critics' Adam step on their stacked parameters (both twin critics, as in an update) with fixed random
    gradients: the library's ``ProblemAdam`` (one flat ``[P, D]`` buffer, a step count per seed) against
    ``torch.optim.Adam`` on the same tensors with its for-loop, ``foreach`` and ``fused`` implementations (one step
    count per tensor, so not the per-seed rule: the speed a faster kernel could give), in alternating rounds."""
    from bench_module_calls import alternating_medians

    from torchrl_cmdp.optim import ProblemAdam

    loss = make_update(n_seeds, cells, 17, 6, 256).loss
    g = torch.Generator().manual_seed(0)

    def parameters() -> list[torch.Tensor]:
        params = [p.detach().clone().requires_grad_(True) for p in loss.critic_parameters()]
        for p in params:
            p.grad = torch.randn(p.shape, generator=g) * 1e-3
        return params

    optimizers = {
        "`ProblemAdam` (the library's)": ProblemAdam(parameters(), lr=3e-4),
        "`torch.optim.Adam`, for-loop": torch.optim.Adam(parameters(), lr=3e-4, foreach=False),
        "`torch.optim.Adam`, `foreach=True`": torch.optim.Adam(parameters(), lr=3e-4, foreach=True),
        "`torch.optim.Adam`, `fused=True`": torch.optim.Adam(parameters(), lr=3e-4, fused=True),
    }
    times = alternating_medians([(lambda _, o=o: o.step(), None) for o in optimizers.values()], rounds, calls)
    some = next(iter(optimizers.values())).param_groups[0]["params"]
    return [
        f"`python benchmarks/bench_sac_update.py --optimizer` (one thread; {n_seeds} seeds, {cells}×{cells} critics "
        f"of reward and cost, twin: {len(some)} tensors, {sum(p.numel() for p in some):,} numbers; medians of "
        f"{rounds} alternating rounds of {calls} steps):\n",
        "| the critics' Adam step | ms | against `ProblemAdam` |",
        "|---|---|---|",
        *(f"| {name} | {ms:.3f} | {ms / times[0]:.2f}× |" for name, ms in zip(optimizers, times, strict=True)),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 3, 8])
    parser.add_argument("--cells", nargs="+", type=int, default=[64, 128, 256])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--compile", action="store_true", help="torch.compile the networks (compile time excluded)")
    parser.add_argument("--breakdown", action="store_true", help="one configuration's update, part by part")
    parser.add_argument("--replay-storage", action="store_true", help="the replay storage: TorchRL's vs per-seed")
    parser.add_argument("--one-output-layer", action="store_true", help="the last layer: batched matmul vs sum")
    parser.add_argument("--stacked-critics", action="store_true", help="the critics apart vs stacked (a candidate)")
    parser.add_argument("--plain", action="store_true", help="the update on plain tensors: the floor it is held to")
    parser.add_argument("--optimizer", action="store_true", help="the critics' Adam step: ProblemAdam or torch's")
    args = parser.parse_args()
    torch.set_num_threads(1)
    one_cell = args.cells[0] if len(args.cells) == 1 else 64
    studies = {  # flag: (the results file, its title, the study's lines)
        "breakdown": (
            "sac_update_breakdown.md",
            "SAC-Lagrangian update: where the time goes",
            lambda: breakdown(args.seeds[0], one_cell, args.batch, args.steps),
        ),
        "replay_storage": (
            "sac_update_replay_storage.md",
            "SAC-Lagrangian update: the replay sample from TorchRL's storage or the per-seed one",
            lambda: replay_storage(9, 100, one_cell, 3, args.batch),
        ),
        "one_output_layer": (
            "sac_update_one_output_layer.md",
            "SAC-Lagrangian critics' last layer: a padded batched matmul or a multiply and sum",
            lambda: one_output_layer(9, 200, 6, args.batch),
        ),
        "stacked_critics": (
            "sac_update_stacked_critics.md",
            "SAC-Lagrangian critics: a call each or one stacked call",
            lambda: stacked_critics(9, 100, one_cell, 3, args.batch),
        ),
        "plain": (
            "sac_update_plain.md",
            "SAC-Lagrangian update: the library's against the same arithmetic on plain tensors",
            lambda: plain(9, 100, one_cell, 3, args.batch),
        ),
        "optimizer": (
            "sac_update_optimizer.md",
            "SAC-Lagrangian update: the critics' Adam step, the library's or torch's",
            lambda: optimizer_step(9, 500, one_cell, 3),
        ),
    }
    for flag, (name, title, study) in studies.items():
        if getattr(args, flag):
            text = "\n".join(study())
            print(text)
            (ROOT / "benchmarks" / "results" / name).write_text(f"# {title}\n\n{text}\n")
            return
    lines = [
        f"`python benchmarks/bench_sac_update.py --seeds {' '.join(map(str, args.seeds))} --cells "
        f"{' '.join(map(str, args.cells))} --steps {args.steps}{' --compile' * args.compile}` (one thread; obs 17, "
        f"action 6, one cost, batch {args.batch} per seed, twin critics of reward and cost, actor every 2nd step; "
        "set-up = building the parts and the first update, compilation included):\n",
        "| cells | seeds | ms / update (all seeds) | ms / update / seed | min / seed / 10⁶ updates | set-up s |",
        "|---|---|---|---|---|---|",
    ]
    for cells in args.cells:
        for n in args.seeds:
            tic = time.perf_counter()
            update = make_update(n, cells, 17, 6, args.batch, args.compile)
            time_updates(update, n, 1)  # the first call compiles (with --compile)
            build = time.perf_counter() - tic
            seconds = time_updates(update, n, args.steps)
            per_seed = seconds / n
            line = (
                f"| {cells}×{cells} | {n} | {1e3 * seconds:.2f} | {1e3 * per_seed:.2f} | {per_seed * 1e6 / 60:.1f} "
                f"| {build:.1f} |"
            )
            print(line, flush=True)
            lines.append(line)
    out = ROOT / "benchmarks" / "results" / f"sac_update{'_compiled' * args.compile}.md"
    out.write_text("# SAC-Lagrangian update cost\n\n" + "\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
