"""Agent-steps/s of one process training ALGO with SEEDS seeds vmapped (E1, Table 1 settings).

    python benchmarks/learner_rate.py td3 1          # one seed
    python benchmarks/learner_rate.py td3 8          # 8 seeds in one program (loop.train_chunk_seeds)
    (python benchmarks/learner_rate.py td3 1 & python benchmarks/learner_rate.py td3 1 & wait)

The last line runs two processes side by side, to see whether a second process adds
throughput. One update per env step after a 256-step warm-up; median of 3 chunks of 300 steps
after a compile chunk. `train_throughput.py` is the full comparison with SB3.
"""

import dataclasses
import statistics
import sys
import time

import jax

from uavpath.agents import PRESETS, functional, loop

algo, seeds, steps = sys.argv[1], int(sys.argv[2]), 300
cfg = dataclasses.replace(PRESETS[algo], learning_starts=256)
env = functional.uavpath_env("E1")
if seeds == 1:
    carry = loop.init_carry(env, cfg, 0)
    run = lambda c: loop.train_chunk(env, cfg, c, steps)  # noqa: E731
else:
    carry = loop.init_seeds(env, cfg, range(seeds))
    run = lambda c: loop.train_chunk_seeds(env, cfg, c, steps)  # noqa: E731
carry, _ = jax.block_until_ready(run(carry))
times = []
for _ in range(3):
    t = time.perf_counter()
    carry, _ = jax.block_until_ready(run(carry))
    times.append((time.perf_counter() - t) / steps)
m = statistics.median(times)
print(f"{algo} x{seeds}: {m * 1e3:.2f} ms per vector step, {seeds / m:.0f} agent-steps/s")
