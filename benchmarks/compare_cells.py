"""Whether re-run benchmark cells reproduce their earlier runs: each cell's ``metrics.csv`` in the working tree
against the same file at an earlier commit, in every column but time (``TIMING_COLUMNS``).

python benchmarks/compare_cells.py --base 3de5f6f      # every cell whose metrics.csv changed since that commit
"""

from __future__ import annotations

import argparse
import csv
import io
import subprocess
from pathlib import Path

from torchrl_cmdp.io.checkpoint import TIMING_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
RUNS = "benchmarks/results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the commit holding the earlier runs")
    args = parser.parse_args()
    changed = subprocess.run(
        ["git", "diff", "--name-only", args.base, "--", RUNS], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout.split()
    for name in sorted(p for p in changed if p.endswith("/metrics.csv")):
        old = subprocess.run(["git", "show", f"{args.base}:{name}"], capture_output=True, text=True, cwd=ROOT)
        if old.returncode:
            print(f"{name}: new (no earlier run at {args.base})")
            continue
        before = list(csv.DictReader(io.StringIO(old.stdout)))
        with open(ROOT / name, newline="") as f:
            after = list(csv.DictReader(f))
        keys = [k for k in before[0] if k not in TIMING_COLUMNS]
        same = len(before) == len(after) and all(
            all(b[k] == a[k] for k in keys) for b, a in zip(before, after, strict=False)
        )
        print(f"{name}: {len(after)} rows, {'identical' if same else 'DIFFERENT'} outside the time columns")


if __name__ == "__main__":
    main()
