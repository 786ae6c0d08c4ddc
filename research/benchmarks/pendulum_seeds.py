"""How robust is tests/test_ppo.py::test_pendulum_learns? Train its setup from many seeds at
once and print each seed's first and last chunk, and the test's statistics over groups of five.

    XLA_FLAGS=--xla_cpu_max_isa=AVX2 python research/benchmarks/pendulum_seeds.py --seeds 40

Run it once per XLA CPU setting (a process reads XLA_FLAGS when JAX starts); research/pendulum-test.md
holds the numbers. ``--broken`` trains learners that do not learn (no learning rate, a tiny one,
one epoch of far-sighted targets): the test must fail for their groups.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
from test_ppo import PENDULUM, pendulum_runs  # noqa: E402  (the test's own setup)

BROKEN = {  # learners that must fail the test
    "none": {},
    "no-learning": {"learning_rate": 1e-9},  # (0 is refused by the config)
    "tiny-learning": {"learning_rate": 1e-5},  # learns, too slowly for 100k steps
    "far-sighted": {"gamma": 0.999, "gae_lambda": 0.999, "update_epochs": 1},  # a weak learner
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=40, help="seeds 0 … N-1, in groups of five")
    p.add_argument("--first", type=int, default=0, help="first seed")
    p.add_argument("--broken", choices=BROKEN, default="none", help="train a learner that should fail")
    p.add_argument("--json", help="also write the per-seed table here")
    args = p.parse_args()
    config = dataclasses.replace(PENDULUM, **BROKEN[args.broken])
    seeds = np.arange(args.first, args.first + args.seeds)
    start = time.perf_counter()
    _, _, means = pendulum_runs(seeds, config)
    wall = time.perf_counter() - start
    first, last = means[:, 0], means[:, -1]
    whole = len(seeds) // 5 * 5
    medians = np.median(last[:whole].reshape(-1, 5), axis=1)  # the test's two assertions, per group
    passed = (medians > -400) & (first[:whole].reshape(-1, 5).max(axis=1) < -900)
    flags = os.environ.get("XLA_FLAGS", "")
    print(f"XLA_FLAGS={flags!r} broken={args.broken} machine={platform.machine()} "
          f"load={os.getloadavg()[0]:.2f} seeds={len(seeds)} wall={wall:.0f}s")
    print(f"  last chunk, per seed: median {np.median(last):.0f}, min {last.min():.0f}, "
          f"below -400: {int((last < -400).sum())} of {len(last)}; first chunk max {first.max():.0f}")
    print(f"  groups of five: median of medians {np.median(medians):.0f}, worst {medians.min():.0f}, "
          f"best {medians.max():.0f}; the test passes for {int(passed.sum())} of {len(medians)}")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "xla_flags": flags, "broken": args.broken, "seeds": seeds.tolist(),
            "means": np.round(means, 1).tolist(), "group_medians": np.round(medians, 1).tolist(),
            "passed": int(passed.sum()), "groups": len(medians), "wall_s": round(wall)}))


if __name__ == "__main__":
    main()
