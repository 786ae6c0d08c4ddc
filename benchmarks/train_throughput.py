"""Training throughput: env-steps/s with one update per step at Table 1 settings.

    python benchmarks/train_throughput.py [--steps 3000] [--seeds 8] [--repeats 3] [--no-sb3]

Every peer runs in its own process (two numeric libraries' thread pools in one process slow
each other down), on E1, networks 256-256, batch 128, buffer 2^17, after the warm-up so
that every step updates:

* ``td3``, ``itd3`` (ours, one run: a jitted ``lax.scan`` chunk with the env inside);
* ``itd3 × S seeds`` vmapped in one process (``loop.train_chunk_seeds``), reported as
  agent-steps/s summed over the seeds (one agent-step = one env step + one update);
* Stable-Baselines3's TD3 through the Gymnasium adapter (``bench`` extra), ``train_freq=1``,
  ``gradient_steps=1``;
* the float32 matmul floor of one TD3 update (``learner_profile.matmul_floor``: every
  matmul of ``td3.update`` timed alone at its own shapes, summed).

Medians of ``--repeats`` timed chunks after a compile/warm-up chunk; ratios are taken
between figures measured in this one invocation. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import time


def _ours(algo: str, steps: int, repeats: int, seeds: int) -> float:
    import jax

    from uavpath.agents import PRESETS, functional, loop

    cfg = dataclasses.replace(PRESETS[algo], learning_starts=256)
    env = functional.uavpath_env("E1")
    if seeds == 1:
        carry = loop.init_carry(env, cfg, 0)
        run = lambda c: loop.train_chunk(env, cfg, c, steps)  # noqa: E731
    else:
        carry = loop.init_seeds(env, cfg, range(seeds))
        run = lambda c: loop.train_chunk_seeds(env, cfg, c, steps)  # noqa: E731
    carry, _ = jax.block_until_ready(run(carry))  # compile, and get past the warm-up
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        carry, _ = jax.block_until_ready(run(carry))
        rates.append(steps / (time.perf_counter() - t))
    return seeds * statistics.median(rates)  # agent-steps/s, all seeds together


def _sb3(steps: int, repeats: int) -> float:
    import numpy as np
    import torch
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    from uavpath.world.gym_env import UAVPathEnv

    torch.set_num_threads(os.cpu_count() or 1)
    env = UAVPathEnv("E1")
    model = TD3(
        "MlpPolicy", env, learning_rate=1e-3, buffer_size=2**17, batch_size=128, tau=0.01,
        gamma=0.99, policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5,
        train_freq=1, gradient_steps=1, learning_starts=256,
        action_noise=NormalActionNoise(np.zeros(4), 0.1 * np.ones(4)),
        policy_kwargs={"net_arch": [256, 256]}, device="cpu", verbose=0, seed=0,
    )
    model.learn(total_timesteps=256 + steps // 4)  # warm-up
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        model.learn(total_timesteps=steps, reset_num_timesteps=False)
        rates.append(steps / (time.perf_counter() - t))
    return statistics.median(rates)


def _child(args) -> None:
    kind = args.child
    if kind == "sb3":
        print(json.dumps({"rate": _sb3(args.steps, args.repeats)}))
    elif kind == "floor":
        from learner_profile import matmul_floor

        print(json.dumps({"seconds": matmul_floor(args.repeats)}))
    else:
        algo, seeds = kind.split(":")
        print(json.dumps({"rate": _ours(algo, args.steps, args.repeats, int(seeds))}))


def _run_child(kind: str, args) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child", kind, "--steps", str(args.steps),
         "--repeats", str(args.repeats)],
        check=True, capture_output=True, text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--no-sb3", action="store_true")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(args)
        return
    print(f"# train throughput — {platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.1f}\n")
    rows = {
        "td3 (one run)": _run_child("td3:1", args)["rate"],
        "itd3 (one run)": _run_child("itd3:1", args)["rate"],
        f"itd3 × {args.seeds} seeds vmapped (agent-steps/s, all seeds)": _run_child(
            f"itd3:{args.seeds}", args
        )["rate"],
    }
    if not args.no_sb3:
        rows["Stable-Baselines3 TD3 (Gymnasium adapter)"] = _run_child("sb3", args)["rate"]
    floor = _run_child("floor", args)["seconds"]
    sb3 = rows.get("Stable-Baselines3 TD3 (Gymnasium adapter)")
    print("| learner | env-steps/s | × SB3 TD3 | fraction of matmul floor |")
    print("|---|---:|---:|---:|")
    for name, rate in rows.items():
        ratio = f"{rate / sb3:.2f}" if sb3 else "–"
        print(f"| {name} | {rate:,.0f} | {ratio} | {rate * floor:.2f} |")
    print(f"\nmatmul floor of one update: {floor * 1e3:.2f} ms ({1 / floor:,.0f} updates/s)")


if __name__ == "__main__":
    main()
