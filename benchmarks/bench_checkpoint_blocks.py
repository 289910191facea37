"""What an off-policy checkpoint costs to write: the whole buffer in ``checkpoint.pt`` against its blocks
(``checkpoint.blocks/``, docs/conventions.md §resume), for a buffer of HalfCheetah's sizes.

python benchmarks/bench_checkpoint_blocks.py                          # 3 seeds, 3·10⁵ steps, then 10⁴ more
python benchmarks/bench_checkpoint_blocks.py --steps 1000000 --new 50000

A replay storage of ``--steps`` elements of ``--seeds`` seeds (observation 17, action 6, reward, one cost, done
flags, next observation: 170 bytes per seed and step) is saved once, then ``--new`` steps are appended and it is
saved again, each way, into a temporary directory. Prints seconds and megabytes written for each save and writes
``benchmarks/results/checkpoint_blocks.md``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDict

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from torchrl_cmdp.io.checkpoint import BLOCK_BYTES, Checkpoints, save_checkpoint  # noqa: E402
from torchrl_cmdp.io.files import write_block  # noqa: E402


def buffer(steps: int, seeds: int, generator: torch.Generator) -> TensorDict:
    """Random transitions with HalfCheetah-velocity's keys and sizes, batch ``[steps, seeds]``."""
    shape = (steps, seeds)
    rand = lambda *tail: torch.randn(*shape, *tail, generator=generator)  # noqa: E731
    flags = lambda: torch.zeros(*shape, 1, dtype=torch.bool)  # noqa: E731
    next_ = {"observation": rand(17), "reward": rand(1), "cost": rand(1), "done": flags(), "terminated": flags()}
    return TensorDict({"observation": rand(6 + 11), "action": rand(6), "next": next_}, batch_size=shape)


def files(directory: Path) -> dict[Path, int]:
    return {f: f.stat().st_mtime_ns for f in directory.rglob("*") if f.is_file()}


def written(before: dict[Path, int], after: dict[Path, int]) -> float:
    """Megabytes of the files a save created or rewrote."""
    return sum(f.stat().st_size for f, t in after.items() if before.get(f) != t) / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--new", type=int, default=10_000, help="steps appended between the two saves")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    full = buffer(args.steps + args.new, args.seeds, torch.Generator().manual_seed(0))
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        for way in ("one file", "blocks"):
            directory = Path(tmp) / way.replace(" ", "_")
            directory.mkdir()
            path = directory / "checkpoint.pt"
            checkpoints = Checkpoints(path, 1)
            times, sizes = [], []
            for n in (args.steps, args.steps + args.new):
                state = {"replay": full[:n].clone()}
                before = files(directory)
                tic = time.perf_counter()
                if way == "blocks":
                    checkpoints.save(state)
                else:
                    save_checkpoint(path, state)
                times.append(time.perf_counter() - tic)
                sizes.append(written(before, files(directory)))
            line = f"| {way} | {times[0]:.2f} s | {sizes[0]:.0f} MB | {times[1]:.2f} s | {sizes[1]:.1f} MB |"
            print(line)
            lines.append(line)
    table = "\n".join(
        [
            f"`python benchmarks/bench_checkpoint_blocks.py --steps {args.steps} --new {args.new} --seeds "
            f"{args.seeds}` (blocks of {BLOCK_BYTES // 2**20} MiB, one thread, {time.strftime('%Y-%m-%d')}):",
            "",
            f"| checkpoint | first save ({args.steps} steps) | written | next save (+{args.new} steps) | written |",
            "|---|---|---|---|---|",
            *lines,
        ]
    )
    write_block(ROOT / "benchmarks" / "results" / "checkpoint_blocks.md", "checkpoint_blocks", table)


if __name__ == "__main__":
    main()
