"""Agent-steps/s of one process training ALGO with SEEDS seeds vmapped (E1, Table 1 settings).

    python benchmarks/learner_rate.py td3 1          # one seed
    python benchmarks/learner_rate.py td3 8          # 8 seeds in one program (loop.train_chunk_seeds)
    (python benchmarks/learner_rate.py td3 1 & python benchmarks/learner_rate.py td3 1 & wait)

The last line runs two processes side by side, to see whether a second process adds
throughput. One update per env step after a 256-step warm-up; median of 3 chunks of 300 steps
after a compile chunk. `train_throughput.py` is the full comparison with SB3.
"""

import sys

from train_throughput import _ours  # the same measurement as the full comparison

algo, seeds = sys.argv[1], int(sys.argv[2])
rate = _ours(algo, steps=300, repeats=3, seeds=seeds)  # agent-steps/s, all seeds together
print(f"{algo} x{seeds}: {seeds / rate * 1e3:.2f} ms per vector step, {rate:.0f} agent-steps/s")
