"""Stable-Baselines3 TD3's learning curve on E1, measured the way `uavpath benchmark` measures ours.

    python research/benchmarks/time_to_success_sb3.py [--steps 40000] [--every 5000] [--episodes 100]
                                             [--seed 0] [--threshold 82.55] [--threads N] [--json F]

SB3's TD3 trains at Table 1 settings (256-256, batch 128, buffer 2^17, τ 0.01, γ 0.99, lr 1e-3,
policy delay 2, target noise 0.2 clipped at 0.5) with our defaults for what Table 1 leaves
open (10,000 random warm-up steps, Gaussian exploration σ 0.1), through the Gymnasium adapter
``UAVPathEnv("E1")``. Every ``--every`` env steps it pauses for a greedy test of ``--episodes``
episodes on exactly the worlds our trials' learning curves fly (the validation worlds of
``uavpath.experiments.validation`` for seed ``--seed``), and prints the training wall time so
far, the env steps and the success rate, then the time at which SR first reached the
threshold (the paper's 82.55 %), if it did. (research/time-to-success.md was measured at
6e3be7e, when both curves flew the test worlds of ``evaluate_run``, seed + 1 000 000.)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time


def greedy_success_rate(model, scenario: str, seed: int, episodes: int) -> float:
    """SR (%) of ``model``'s deterministic policy on the validation worlds of our runs."""
    import jax
    import numpy as np

    from uavpath.experiments import evaluate, validation
    from uavpath.world import env as core

    params = core.make_params(scenario)
    # the keys of validation.validate, so that the worlds are those of our trials' curves
    reset_keys, k_act = evaluate.episode_keys(
        evaluate.scenario_key(seed + validation.VALIDATION_SEED_OFFSET, scenario), episodes
    )
    reset = jax.jit(jax.vmap(core.reset, in_axes=(0, None)))
    obs, states = reset(reset_keys, params)
    step = jax.jit(jax.vmap(core.step, in_axes=(None, 0, 0, None)))
    done = np.zeros(episodes, bool)
    success = np.zeros(episodes, bool)
    for _ in range(int(params.max_steps)):
        action, _ = model.predict(np.asarray(obs), deterministic=True)
        obs, states, _, term, trunc, info = step(k_act, states, action.astype(np.float32), params)
        live = ~done
        success |= live & np.asarray(info["success"])
        done |= np.asarray(term) | np.asarray(trunc)
        if done.all():
            break
    return float(100.0 * success.mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40_000)
    ap.add_argument("--every", type=int, default=5_000)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threshold", type=float, default=82.55)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="torch threads (all CPUs)")
    ap.add_argument("--json", help="write the curve to this file")
    args = ap.parse_args()

    import numpy as np
    import torch
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    from uavpath.world.gym_env import UAVPathEnv

    torch.set_num_threads(args.threads)
    model = TD3(
        "MlpPolicy", UAVPathEnv("E1"), learning_rate=1e-3, buffer_size=2**17, batch_size=128, tau=0.01,
        gamma=0.99, policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5,
        train_freq=1, gradient_steps=1, learning_starts=10_000,
        action_noise=NormalActionNoise(np.zeros(4), 0.1 * np.ones(4)),
        policy_kwargs={"net_arch": [256, 256]}, device="cpu", verbose=0, seed=args.seed,
    )
    print(f"# SB3 TD3 on E1 — {platform.machine()}, {os.cpu_count()} cores, torch threads "
          f"{torch.get_num_threads()}, load {os.getloadavg()[0]:.1f}\n")
    print("| env steps | train wall (s) | greedy SR (%) |\n|---:|---:|---:|")
    curve, wall, first = [], 0.0, None
    while model.num_timesteps < args.steps:
        start = time.perf_counter()
        model.learn(total_timesteps=args.every, reset_num_timesteps=False)
        wall += time.perf_counter() - start
        sr = greedy_success_rate(model, "E1", args.seed, args.episodes)
        curve.append({"env_step": int(model.num_timesteps), "train_wall_s": wall, "SR": sr})
        print(f"| {model.num_timesteps} | {wall:.0f} | {sr:.1f} |", flush=True)
        if first is None and sr >= args.threshold:
            first = curve[-1]
    if first:
        print(f"\nfirst reached SR >= {args.threshold}% after {first['env_step']} env steps, "
              f"{first['train_wall_s']:.0f} s of training")
    else:
        print(f"\ndid not reach SR >= {args.threshold}% in {args.steps} env steps ({wall:.0f} s of training)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"curve": curve, "first": first, "args": vars(args)}, f, indent=2)


if __name__ == "__main__":
    main()
