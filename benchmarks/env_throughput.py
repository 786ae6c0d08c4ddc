"""Env-steps per second of the jitted core inside ``lax.scan``, and µs per Gymnasium step.

    python benchmarks/env_throughput.py [--scenarios E4,E8] [--envs 1,64,1024,8192] [--repeats 5]

For each scenario and batch size N, a jitted ``lax.scan`` of ``--steps`` autoreset steps with
uniform random actions runs ``--repeats`` times after a warm-up; the median is reported. The
scan sums every observation and reward, as a learner would read them (it once did not,
and XLA removed the LIDAR and reward as dead code: those figures were about 2x too high).
The Gymnasium adapter is timed the same way with a fixed action (one env, numpy in and out),
next to the floor of any single-env jitted call on this backend: a trivial jitted function
with the adapter's inputs and outputs (flat state and action in, flat state and packed row
out). Prints a Markdown table with the machine and the load average before and after;
timings on a loaded machine are noisy, so compare variants within one run.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from uavpath import env as core
from uavpath.gym_env import UAVPathEnv


def scan_rollout(params: core.EnvParams, n_envs: int, n_steps: int):
    """A jitted function ``key -> final states`` running ``n_steps`` steps of ``n_envs`` envs."""
    v_reset = jax.vmap(core.reset, in_axes=(0, None))

    def run(key):
        k_reset, k_run = jax.random.split(key)
        _, states = v_reset(jax.random.split(k_reset, n_envs), params)

        def body(carry, key):
            states, done_count, checksum = carry
            k_act, k_step = jax.random.split(key)
            actions = jax.random.uniform(k_act, (n_envs, core.ACTION_SIZE), minval=-1, maxval=1)
            obs, states, reward, term, trunc, _ = core.vector_autoreset_step(
                jax.random.split(k_step, n_envs), states, actions, params
            )
            # Consume what a learner consumes: unused outputs would be dead code to XLA,
            # which then skips the LIDAR and the reward altogether.
            checksum = checksum + jnp.sum(obs) + jnp.sum(reward)
            return (states, done_count + jnp.sum(term | trunc), checksum), None

        carry = (states, 0, jnp.zeros(()))
        (states, done, checksum), _ = jax.lax.scan(body, carry, jax.random.split(k_run, n_steps))
        return states.pos, done, checksum

    return jax.jit(run)


def time_scan(params, n_envs: int, n_steps: int, repeats: int) -> float:
    run = scan_rollout(params, n_envs, n_steps)
    jax.block_until_ready(run(jax.random.PRNGKey(0)))  # compile and warm up
    rates = []
    for r in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(run(jax.random.PRNGKey(r + 1)))
        rates.append(n_envs * n_steps / (time.perf_counter() - t))
    return statistics.median(rates)


def time_gym(scenario: str, n_steps: int, repeats: int) -> float:
    env = UAVPathEnv(scenario)
    env.reset(seed=0)
    action = np.array([0.3, 0.0, 0.0, 0.1], np.float32)  # a slow drift: few episode ends
    for _ in range(10):
        env.step(action)
    times = []
    for _ in range(repeats):
        env.reset(seed=0)
        t = time.perf_counter()
        for _ in range(n_steps):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        times.append((time.perf_counter() - t) / n_steps * 1e6)
    return statistics.median(times)


def time_floor(scenario: str, n_steps: int, repeats: int) -> float:
    """µs per call of a trivial jitted function with the adapter's inputs and outputs."""
    env = UAVPathEnv(scenario)
    env.reset(seed=0)
    flat = env._flat
    n_out = core.OBS_SIZE + 20
    trivial = jax.jit(lambda f, a: (f + a[0], jnp.zeros(n_out) + a[1]))
    action = np.zeros(core.ACTION_SIZE, np.float32)
    jax.block_until_ready(trivial(flat, action))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n_steps):
            flat, packed = trivial(flat, action)
            np.asarray(packed)
        times.append((time.perf_counter() - t) / n_steps * 1e6)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="E1,E4,E8")
    ap.add_argument("--envs", default="1,64,1024,8192")
    ap.add_argument("--steps", type=int, default=0, help="scan length (default: ~2M env-steps)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--gym-steps", type=int, default=2000)
    args = ap.parse_args()
    print(
        f"# env throughput — {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, jax {jax.__version__}, backend {jax.default_backend()}, "
        f"load average {os.getloadavg()[0]:.2f}\n"
    )
    sizes = [int(n) for n in args.envs.split(",")]
    columns = [f"N={n} (steps/s)" for n in sizes] + ["gym adapter (µs/step)", "trivial jit floor (µs)"]
    print("| scenario | " + " | ".join(columns) + " |")
    print("|---|" + "---:|" * (len(sizes) + 2))
    for name in args.scenarios.split(","):
        params = core.make_params(name)
        row = []
        for n in sizes:
            n_steps = args.steps or max(50, min(2000, 2_000_000 // n))
            row.append(f"{time_scan(params, n, n_steps, args.repeats):,.0f}")
        gym_us = time_gym(name, args.gym_steps, args.repeats)
        floor_us = time_floor(name, args.gym_steps, args.repeats)
        print(f"| {name} | " + " | ".join(row) + f" | {gym_us:.1f} | {floor_us:.1f} |", flush=True)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
