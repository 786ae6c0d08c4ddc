"""Which reward preset should be the default? Train ``itd3`` on E1 with each, several seeds.

    python research/benchmarks/reward_default.py [--seeds 0,1,2] [--steps 30000] [--out runs/reward-default]

Each trial is ``uavpath train`` (own process, so trials do not share thread pools) followed by
``uavpath evaluate`` of its final policy on 200 held-out E1 episodes. Prints a Markdown table
of SR/CR/LR per preset and seed and their means, and writes it to ``--report`` if given.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path


def trial(out: Path, reward: str, seed: int, steps: int, episodes: int) -> dict:
    run = out / f"{reward}-seed{seed}"
    config = out / f"{reward}.toml"
    config.write_text(f'[env]\nreward = "{reward}"\n')
    t0 = time.perf_counter()
    if not (run / "checkpoint.npz").exists():
        subprocess.run(
            [sys.executable, "-m", "uavpath.cli", "train", "--algo", "itd3", "--scenario", "E1",
             "--steps", str(steps), "--seed", str(seed), "--config", str(config), "--out", str(run),
             "--no-progress"],
            check=True,
        )
    train_s = time.perf_counter() - t0
    result = run / "eval.json"
    subprocess.run(
        [sys.executable, "-m", "uavpath.cli", "evaluate", str(run), "--scenarios", "E1",
         "--episodes", str(episodes), "--json", str(result)],
        check=True, stdout=subprocess.DEVNULL,
    )
    figures = json.loads(result.read_text())["scenarios"]["E1"]
    return {"reward": reward, "seed": seed, "train_s": train_s, **figures}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--steps", type=int, default=30_000)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--out", default="runs/reward-default")
    ap.add_argument("--report", help="also write the table to this Markdown file")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [
        trial(out, reward, int(seed), args.steps, args.episodes)
        for reward in ("paper", "progress")
        for seed in args.seeds.split(",")
    ]
    lines = [
        f"itd3 on E1, {args.steps} env steps per trial, {args.episodes} evaluation episodes "
        "(greedy policy, held-out seeds)",
        "",
        "| reward | seed | SR (%) | CR (%) | LR (%) | out of bounds (%) | AR | train (s) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['reward']} | {r['seed']} | {r['SR']:.1f} | {r['CR']:.1f} | {r['LR']:.1f} | "
            f"{r['out_of_bounds_rate']:.1f} | {r['AR']:.1f} | {r['train_s']:.0f} |"
        )
    for reward in ("paper", "progress"):
        sr = [r["SR"] for r in rows if r["reward"] == reward]
        lines.append(f"| **{reward}, mean** | | **{statistics.mean(sr):.1f}** | | | | | |")
    table = "\n".join(lines)
    print(table)
    if args.report:
        Path(args.report).write_text(table + "\n")


if __name__ == "__main__":
    main()
