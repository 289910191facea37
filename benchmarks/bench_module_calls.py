"""Per-call costs of the locomotion trainer, each against what it replaced (docs/neural.md §speed):

* writing a network's outputs into a TensorDict: tensordict's ``TensorDictModule`` vs ``TensorOutputModule``;
* drawing each seed's actions: ``PerProblemSampler`` with a distribution per seed vs its batched draws
  (``sample_per_problem``);
* a minibatch's loss and backward pass, the networks in TorchRL's functional form vs called as they are
  (``functional=True`` / ``False``);
* the actor's and the critics' losses of a minibatch: a backward pass each (``LossEpochs``) vs one over their sum
  (a candidate: the parameters are disjoint, so the gradients are the same);
* an epoch's minibatches: a gather per minibatch vs one gather per epoch and its slices
  (``updates.PerSeedMinibatches``);
* a step of ``ProblemAdam`` (a step count per seed, masked steps) against ``torch.optim.Adam``;
* a collector batch of 3 seeds × 8 HalfCheetah envs: the vector env's flat batch unflattened by TorchRL's
  ``BatchSizeTransform`` vs declared ``[seeds, envs]`` by its wrapper (``GymVectorEnv(problems=3)``);
* a collector batch of the same: TorchRL's trajectory ids written at every step (its default) vs none
  (``make_collector``'s ``track_traj_ids=False``);
* for scale, not a change: torch's activations on a minibatch's hidden layer (``tanh``, the networks', vs
  ``sigmoid`` and ``relu``), and two candidates left: the actor's tanh layers as ``2σ(2x) − 1``, and the actor
  network under ``torch.compile``.

    python benchmarks/bench_module_calls.py              # HalfCheetah's networks, 3 seeds
    python benchmarks/bench_module_calls.py --rounds 9

Runs in the safe-control recipe's import environment (its ``sys.path``, where ``TensorDict.from_any``'s search for
pandas walks every entry), one thread. The two sides of each row run on the same networks and data, timed in
alternating rounds, so that a machine whose speed drifts (another job, a busy host) slows both alike; the medians
over the rounds are printed with their ratio. The two sides compute the same numbers (the sampler's draws:
``tests/modules/test_sampling.py``; the losses: ``tests/objectives/test_objectives.py``; the seeds' batch:
``tests/envs/test_gym.py``).
Writes ``benchmarks/results/module_calls.md``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))

from torchrl_cmdp.io.files import write_block  # noqa: E402


def per_call_ms(module, tensordict, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        module(tensordict)
    return (time.perf_counter() - start) / calls * 1e3


def alternating_medians(calls_of: list[tuple], rounds: int, calls: int) -> list[float]:
    """Median ms per call of each ``(function, argument)`` over ``rounds`` rounds of ``calls`` calls, the functions
    in turn within each round."""
    times = [[per_call_ms(function, argument, calls) for function, argument in calls_of] for _ in range(rounds)]
    return [statistics.median(column) for column in zip(*times, strict=True)]


def main(rounds: int, calls: int) -> str:
    import safe_control  # noqa: F401  (the recipe's imports and sys.path, as in a run)
    import torch
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule
    from torchrl.data import Bounded

    from torchrl_cmdp.modules import sampling
    from torchrl_cmdp.modules.networks import (
        StateIndependentScale,
        TensorOutputModule,
        make_actor,
        make_critic,
        make_mlp,
    )
    from torchrl_cmdp.objectives import ConstrainedCriticLoss
    from torchrl_cmdp.objectives.ppo import PerSampleClipPPOLoss
    from torchrl_cmdp.optim import ProblemAdam
    from torchrl_cmdp.updates.minibatches import PerSeedMinibatches

    torch.set_num_threads(1)
    seeds = [1, 2, 3]
    cases = {  # HalfCheetah: 17 observations, 6 actions, the recipe's [64, 64] tanh networks
        "actor (loc, scale), a collector step of 3 × 8 envs": (
            torch.nn.Sequential(make_mlp(17, 6, (64, 64), "tanh", seeds), StateIndependentScale(6, len(seeds))),
            ["loc", "scale"],
            [3, 8],
        ),
        "critic (state_value), a minibatch of 3 × 100": (
            make_mlp(17, 1, (64, 64), "tanh", seeds),
            ["state_value"],
            [3, 100],
        ),
    }
    lines = [
        f"`python benchmarks/bench_module_calls.py --rounds {rounds}` — median ms per call over {rounds} alternating "
        f"rounds of {calls} calls, one thread, in the safe-control recipe's process environment.",
        "",
        "| network | TensorDictModule | TensorOutputModule | saved per call | ratio |",
        "|---|---|---|---|---|",
    ]
    for name, (net, out_keys, batch) in cases.items():
        td = TensorDict(observation=torch.randn(*batch, 17), batch_size=batch)
        plain = TensorDictModule(net, in_keys=["observation"], out_keys=out_keys)
        direct = TensorOutputModule(net, in_keys=["observation"], out_keys=out_keys)
        with torch.no_grad():
            a, b = alternating_medians([(plain, td), (direct, td)], rounds, calls)
        lines.append(f"| {name} | {a:.3f} | {b:.3f} | {a - b:.3f} | {a / b:.2f}× |")
    actor = make_actor(  # the recipe's Gaussian actor, a collector step of 3 seeds × 8 envs
        17,
        Bounded(-1.0, 1.0, shape=(3, 8, 6)),
        num_cells=[64, 64],
        activation="tanh",
        distribution="normal",
        seeds=seeds,
    )
    sampler = sampling.PerProblemSampler(actor, len(seeds))
    td = TensorDict(observation=torch.randn(3, 8, 17), batch_size=[3, 8])
    batched_draw = sampling.sample_per_problem
    times = {"per seed": [], "batched": []}
    for _ in range(rounds):
        sampling.sample_per_problem = lambda *args: None  # the per-problem path: a distribution per seed
        try:
            times["per seed"].append(per_call_ms(sampler, td, calls))
        finally:
            sampling.sample_per_problem = batched_draw
        times["batched"].append(per_call_ms(sampler, td, calls))
    a, b = statistics.median(times["per seed"]), statistics.median(times["batched"])
    lines += [
        "",
        "| PerProblemSampler, a collector step of 3 seeds × 8 envs (actor included) | a distribution per seed |"
        " batched draws | saved per call | ratio |",
        "|---|---|---|---|---|",
        f"| Gaussian actor, [64, 64] tanh | {a:.3f} | {b:.3f} | {a - b:.3f} | {a / b:.2f}× |",
        "",
        "| a minibatch of 3 seeds × 100, loss + backward | functional | as it is | saved per call | ratio |",
        "|---|---|---|---|---|",
    ]
    critic = make_critic(17, 1, "state_value", num_cells=[64, 64], activation="tanh", seeds=seeds)
    cost_critic = make_critic(17, 1, "cost_value", num_cells=[64, 64], activation="tanh", seeds=seeds, stream=2)
    minibatch = TensorDict(observation=torch.randn(3, 100, 17), batch_size=[3, 100])
    with torch.no_grad():
        minibatch = sampler(minibatch)
    minibatch.update(
        {
            "advantage": torch.randn(3, 100, 1),
            "value_target": torch.randn(3, 100, 1),
            "cost_value_target": torch.randn(3, 100, 1),
        }
    )
    losses = {
        "PPO-clip actor loss (`PerSampleClipPPOLoss`)": lambda functional: PerSampleClipPPOLoss(
            actor, None, critic_coeff=None, entropy_bonus=False, reduction="none", functional=functional
        ),
        "critics' loss (`ConstrainedCriticLoss`)": lambda functional: ConstrainedCriticLoss(
            critic, cost_critic, reduction="none", functional=functional
        ),
    }

    def total(loss, td):
        """The sum of a loss's ``loss_*`` entries (what ``LossEpochs`` steps on)."""
        return sum(v.sum() for k, v in loss(td).items() if k.startswith("loss_"))

    for name, build in losses.items():

        def step(loss):
            def call(td):
                total(loss, td).backward()
                loss.zero_grad(set_to_none=True)

            return call

        forms = [build(True), build(False)]  # functional, as it is
        a, b = alternating_medians([(step(loss), minibatch) for loss in forms], rounds, calls)
        lines.append(f"| {name} | {a:.3f} | {b:.3f} | {a - b:.3f} | {a / b:.2f}× |")
    actor_loss, critics_loss = (build(False) for build in losses.values())

    def backward(passes: int):
        def call(td):
            if passes == 2:  # LossEpochs: the actor's loss and the critics' loss, a backward pass each
                total(actor_loss, td).backward()
                total(critics_loss, td).backward()
            else:
                (total(actor_loss, td) + total(critics_loss, td)).backward()
            actor_loss.zero_grad(set_to_none=True)
            critics_loss.zero_grad(set_to_none=True)

        return call

    a, b = alternating_medians([(backward(2), minibatch), (backward(1), minibatch)], rounds, calls)
    lines += [
        "",
        "| a minibatch of 3 seeds × 100, both losses + backward | two backward passes | one backward pass | saved per"
        " call | ratio |",
        "|---|---|---|---|---|",
        f"| PPO-clip actor loss and critics' loss | {a:.3f} | {b:.3f} | {a - b:.3f} | {a / b:.2f}× |",
    ]
    lines += [
        "",
        "| an epoch of 80 minibatches of 3 seeds × 100 (the PPO-Lag keys) | a gather per minibatch |"
        " one gather per epoch | saved per epoch | ratio |",
        "|---|---|---|---|---|",
    ]
    batch = minibatch.expand(80, 3, 100).clone().permute(1, 0, 2).reshape(3, 8000)  # [seeds, samples]
    batch = batch.select("observation", "action", "action_log_prob", "advantage", "value_target", "cost_value_target")
    minibatches = PerSeedMinibatches(100, 8000)
    minibatches.seed(seeds)
    rows, order = torch.arange(3).unsqueeze(-1), torch.stack([torch.randperm(8000) for _ in seeds])

    def per_minibatch(samples):
        for start in range(0, 8000, 100):
            samples[rows, order[:, start : start + 100]].reshape(3, -1)

    def per_epoch(samples):
        for _ in minibatches(samples, torch.Size([3])):
            pass

    a, b = alternating_medians([(per_minibatch, batch), (per_epoch, batch)], rounds, max(1, calls // 30))
    lines.append(f"| PPO-Lag's minibatch keys | {a:.2f} | {b:.2f} | {a - b:.2f} | {a / b:.2f}× |")
    params = list(actor.parameters())
    for param in params:
        param.grad = torch.randn_like(param) * 1e-3
    optimizers = [torch.optim.Adam(params, lr=1e-9), ProblemAdam(params, 1e-9)]
    a, b = alternating_medians([(lambda opt: opt.step(), optimizer) for optimizer in optimizers], rounds, calls)
    lines += [
        "",
        "| a step on the actor's parameters (3 seeds) | torch.optim.Adam | ProblemAdam | difference | ratio |",
        "|---|---|---|---|---|",
        f"| ms per step | {a:.3f} | {b:.3f} | {b - a:+.3f} | {b / a:.2f}× |",
    ]
    tables = [*seeds_batch(rounds, steps=1000), *trajectory_ids(rounds, steps=1000), *activations(rounds, calls)]
    tables.extend(hidden_layers(rounds, calls))
    return "\n".join([*lines, *tables]) + "\n"


def activations(rounds: int, calls: int) -> list[str]:
    """ms per call of torch's ``tanh``, ``sigmoid`` and ``relu`` on a ``[3, 800, 64]`` float32 tensor (a hidden layer
    of sMDPO's minibatch of 800 per seed), alternating."""
    import torch

    x = torch.randn(3, 800, 64)
    a, b, c = alternating_medians([(torch.tanh, x), (torch.sigmoid, x), (torch.relu, x)], rounds, calls)
    return [
        "",
        "| an activation on [3, 800, 64] float32 (for scale) | tanh | sigmoid | relu | tanh / sigmoid |",
        "|---|---|---|---|---|",
        f"| ms per call | {a:.3f} | {b:.3f} | {c:.3f} | {a / b:.2f}× |",
    ]


def hidden_layers(rounds: int, calls: int) -> list[str]:
    """ms per forward and backward pass of sMDPO's actor network (3 seeds, ``[64, 64]`` tanh, a minibatch of 800
    per seed): torch's ``tanh`` layers vs two candidates left (docs/neural.md §speed) — ``tanh(x) = 2σ(2x) − 1``
    through torch's cheaper ``sigmoid`` (equal to ~3·10⁻⁷, not bit for bit), and the network under ``torch.compile``
    (inductor; its compile time printed apart), alternating."""
    import torch
    from torch import nn

    from torchrl_cmdp.modules.networks import make_mlp

    class SigmoidTanh(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.sigmoid(x * 2) * 2 - 1

    def network(kind: str) -> nn.Module:
        mlp = make_mlp(17, 6, (64, 64), "tanh", seeds=[1, 2, 3])
        if kind == "2σ(2x) − 1":
            for i, layer in enumerate(mlp):
                if isinstance(layer, nn.Tanh):
                    mlp[i] = SigmoidTanh()
        return torch.compile(mlp) if kind == "torch.compile" else mlp

    x = torch.randn(3, 800, 17)
    networks = {kind: network(kind) for kind in ("tanh", "2σ(2x) − 1", "torch.compile")}

    def step(mlp: nn.Module) -> None:
        mlp(x).sum().backward()

    start = time.perf_counter()
    step(networks["torch.compile"])
    compile_seconds = time.perf_counter() - start
    a, b, c = alternating_medians([(step, mlp) for mlp in networks.values()], rounds, calls)
    return [
        "",
        "| the actor network, 3 seeds × 800, forward + backward | tanh | 2σ(2x) − 1 | torch.compile "
        "| tanh / 2σ(2x) − 1 | tanh / compiled |",
        "|---|---|---|---|---|---|",
        f"| ms per call (compiling: {compile_seconds:.1f} s) | {a:.3f} | {b:.3f} | {c:.3f} | {a / b:.2f}× "
        f"| {a / c:.2f}× |",
    ]


def seeds_batch(rounds: int, steps: int) -> list[str]:
    """ms per collector step of 3 seeds × 8 HalfCheetah envs (the recipe's collector, Gaussian actor, velocity cost
    and observation normalisation), the ``[3, 8]`` batch from TorchRL's ``BatchSizeTransform`` on the flat wrapper (the
    construction before) vs declared by ``GymVectorEnv(problems=3)`` (``make_gym_cmdp``'s), a batch of ``steps``
    steps each, alternating."""
    import gymnasium as gym
    from torchrl.envs import BatchSizeTransform, TransformedEnv

    from torchrl_cmdp.envs.gym import GymVectorEnv, InfoReader, finish_observations, make_gym_cmdp, velocity_signals
    from torchrl_cmdp.modules.networks import make_actor
    from torchrl_cmdp.modules.sampling import PerProblemSampler
    from torchrl_cmdp.trainers.collectors import make_collector
    from torchrl_cmdp.transforms import ConstraintTransform

    signals, keys = velocity_signals("HalfCheetah-v4", [25.0])
    declared = make_gym_cmdp("HalfCheetah-v4", signals, envs=8, problems=3, normalize_observations=True, info_keys=keys)
    copies = [lambda: gym.make("HalfCheetah-v4")] * 24
    flat = GymVectorEnv(gym.vector.SyncVectorEnv(copies, autoreset_mode=gym.vector.AutoresetMode.DISABLED))
    flat.set_info_dict_reader(InfoReader(keys, flat.batch_size))
    unflattened = TransformedEnv(flat, BatchSizeTransform(reshape_fn=lambda td: td.unflatten(0, (3, 8))))
    unflattened.append_transform(ConstraintTransform(list(signals)))
    envs = {"BatchSizeTransform": finish_observations(unflattened, True), "GymVectorEnv(problems=3)": declared}
    actor = make_actor(
        17, declared.action_spec, num_cells=[64, 64], activation="tanh", distribution="normal", seeds=[1, 2, 3]
    )
    sampler = PerProblemSampler(actor, 3)
    collectors = {
        name: make_collector("single", env, sampler, frames_per_batch=24 * steps) for name, env in envs.items()
    }
    return collector_table(per_step_ms(collectors, rounds, steps), steps)


def per_step_ms(collectors: dict, rounds: int, steps: int) -> dict[str, float]:
    """Median ms per env step of each collector's batches of ``steps`` steps, the collectors in alternating rounds
    after a warm-up batch each; shuts them down."""
    times = {name: [] for name in collectors}
    try:
        for collector in collectors.values():
            collector.next()  # warm-up
        for _ in range(rounds):
            for name, collector in collectors.items():
                start = time.perf_counter()
                collector.next()
                times[name].append((time.perf_counter() - start) / steps * 1e3)
    finally:
        for collector in collectors.values():
            collector.shutdown()
    return {name: statistics.median(values) for name, values in times.items()}


def collector_table(ms_per_step: dict[str, float], steps: int) -> list[str]:
    """A table of two collectors' ms per step (before, after), what the second saves and their ratio."""
    (before, a), (after, b) = ms_per_step.items()
    return [
        "",
        f"| a collector step of 3 seeds × 8 HalfCheetah envs (batches of {steps} steps) | {before} | {after} "
        "| saved per step | ratio |",
        "|---|---|---|---|---|",
        f"| ms per step, actor and transforms included | {a:.3f} | {b:.3f} | {a - b:.3f} | {a / b:.2f}× |",
    ]


def trajectory_ids(rounds: int, steps: int) -> list[str]:
    """ms per collector step of 3 seeds × 8 HalfCheetah envs (``make_gym_cmdp``'s env, Gaussian actor): TorchRL's
    collector writing its trajectory ids (its default) vs ``make_collector``'s, which does not (nothing reads them)."""
    from torchrl.collectors import Collector

    from torchrl_cmdp.envs.gym import make_gym_cmdp, velocity_signals
    from torchrl_cmdp.modules.networks import make_actor
    from torchrl_cmdp.modules.sampling import PerProblemSampler
    from torchrl_cmdp.trainers.collectors import make_collector

    signals, keys = velocity_signals("HalfCheetah-v4", [25.0])
    envs = [
        make_gym_cmdp("HalfCheetah-v4", signals, envs=8, problems=3, normalize_observations=True, info_keys=keys)
        for _ in range(2)
    ]
    actor = make_actor(
        17, envs[0].action_spec, num_cells=[64, 64], activation="tanh", distribution="normal", seeds=[1, 2, 3]
    )
    sampler = PerProblemSampler(actor, 3)
    collectors = {
        "TorchRL's trajectory ids": Collector(
            envs[0], sampler, frames_per_batch=24 * steps, total_frames=-1, reset_at_each_iter=True,
            auto_register_policy_transforms=False,
        ),
        "none (`make_collector`)": make_collector("single", envs[1], sampler, frames_per_batch=24 * steps),
    }  # fmt: skip
    return collector_table(per_step_ms(collectors, rounds, steps), steps)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=300)
    args = parser.parse_args()
    for name in ("rounds", "calls"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    text = main(args.rounds, args.calls)
    print(text)
    write_block(ROOT / "benchmarks" / "results" / "module_calls.md", "module_calls", text)
