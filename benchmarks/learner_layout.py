"""Which layout trains most agents per second on this machine: processes, pinning, vmapped seeds.

    python benchmarks/learner_layout.py [--algo itd3] [--seeds 8] [--rounds 2]

Run it on an otherwise idle machine. Each layout runs ``benchmarks/learner_rate.py`` (one
update per env step at Table 1 settings on E1, median of 3 chunks of 300 steps after a
compile chunk) in fresh processes:

* one process, pinned to one core (``taskset``), and unpinned;
* one process per core side by side, pinned each to its own core, and unpinned;
* ``--seeds`` seeds vmapped in one unpinned process (``loop.train_chunk_seeds``).

Layouts alternate for ``--rounds`` rounds, so that the machine's drift hits each alike; the
table gives the median agent-steps/s of each layout (summed over its processes) and the
load average before each round. ``uavpath benchmark`` runs one pinned process per core
(:func:`uavpath.experiments.benchmark.core_groups`) because that layout won here.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
from pathlib import Path

RATE = Path(__file__).with_name("learner_rate.py")


def _start(algo: str, seeds: int, core: int | None) -> subprocess.Popen:
    pin = [] if core is None else ["taskset", "-c", str(core)]  # util-linux, as the machine has
    return subprocess.Popen([*pin, sys.executable, str(RATE), algo, str(seeds)], stdout=subprocess.PIPE,
                            text=True)


def _rate(procs: list[subprocess.Popen]) -> float:
    total = 0.0
    for p in procs:
        out, _ = p.communicate()
        if p.returncode:
            raise RuntimeError(f"learner_rate.py failed with status {p.returncode}")
        total += float(re.search(r"([\d.]+) agent-steps/s", out).group(1))
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", default="itd3")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    layouts = {
        "1 process, pinned to 1 core": lambda: [_start(args.algo, 1, cores[0])],
        "1 process, unpinned": lambda: [_start(args.algo, 1, None)],
        f"{len(cores)} processes, each pinned to its core": lambda: [_start(args.algo, 1, c) for c in cores],
        f"{len(cores)} processes, unpinned": lambda: [_start(args.algo, 1, None) for _ in cores],
        f"{args.seeds} seeds vmapped in 1 unpinned process": lambda: [_start(args.algo, args.seeds, None)],
    }
    rates: dict[str, list[float]] = {name: [] for name in layouts}
    loads = []
    for _ in range(args.rounds):
        loads.append(os.getloadavg()[0])
        for name, start in layouts.items():
            rates[name].append(_rate(start()))
    print(f"# learner layouts — {args.algo}, {platform.machine()}, {len(cores)} cores, "
          f"load before each round {', '.join(f'{x:.1f}' for x in loads)}\n")
    print("| layout | agent-steps/s (median) | runs |")
    print("|---|---:|---|")
    for name, r in rates.items():
        print(f"| {name} | {statistics.median(r):,.0f} | {', '.join(f'{x:,.0f}' for x in r)} |")


if __name__ == "__main__":
    main()
