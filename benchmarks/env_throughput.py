"""Env-steps per second of the jitted core inside ``lax.scan``, and µs per Gymnasium step.

    python benchmarks/env_throughput.py [--scenarios E4,E8] [--envs 1,64,1024,8192] [--repeats 5]
                                        [--devices 1,2] [--async-dispatch]

For each scenario and batch size N, a jitted ``lax.scan`` of ``--steps`` autoreset steps with
uniform random actions runs ``--repeats`` times after a warm-up; the median is reported. The
scan sums every observation and reward, as a learner would read them (it once did not, and XLA
removed the LIDAR and reward as dead code: those figures were about 2x too high). The Gymnasium
adapter, as ``gymnasium.make`` returns it (with Gymnasium's wrappers), is timed with a fixed
action (one env, numpy in and out), next to the floor of any single-env jitted call on this
backend: a trivial jitted function with the adapter's inputs and outputs (flat state and action
in, flat state and packed row out). With ``--devices 1,2`` each batch is also split over 2
devices, one per core (:mod:`uavpath.world.sharding`; a figure in parentheses is the device
count used when N does not divide). Dispatch is synchronous, as creating an adapter makes it,
unless ``--async-dispatch`` (JAX's default; only single-device calls differ). Prints a Markdown
table with the machine and the load average before and after; timings on a loaded machine are
noisy, so compare variants within one run."""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from uavpath.world import cpu, rng, sharding
from uavpath.world import env as core
from uavpath.world.gym_env import UAVPathEnv


def scan_rollout(params: core.EnvParams, n_envs: int, n_steps: int, devices: int = 1):
    """A jitted function ``keys (n_envs, 2) -> per-env results`` running ``n_steps`` autoreset
    steps of ``n_envs`` envs, split over ``devices`` devices (:mod:`uavpath.world.sharding`)."""
    v_reset = jax.vmap(core.reset, in_axes=(0, None))
    # uavpath.world.rng: jax.random's numbers, without the loop XLA:CPU runs its hash in.
    v_split = jax.vmap(lambda k: rng.split(k, 3))
    v_uniform = jax.vmap(lambda k: rng.uniform(k, (core.ACTION_SIZE,), minval=-1, maxval=1))

    def run(keys, params):
        _, states = v_reset(keys, params)

        def body(carry, _):
            keys, states, done_count, checksum = carry
            k = v_split(keys)  # one stream per environment: next key, action key, step key
            obs, states, reward, term, trunc, _ = core.vector_autoreset_step(
                k[:, 2], states, v_uniform(k[:, 1]), params
            )
            # Consume what a learner consumes: unused outputs would be dead code to XLA,
            # which then skips the LIDAR and the reward altogether.
            checksum = checksum + jnp.sum(obs, axis=1) + reward
            return (k[:, 0], states, done_count + (term | trunc), checksum), None

        zeros = jnp.zeros(keys.shape[0])
        carry = (keys, states, zeros.astype(jnp.int32), zeros)
        (_, states, done, checksum), _ = jax.lax.scan(body, carry, None, length=n_steps)
        return states.pos, done, checksum

    return jax.jit(sharding.split_envs(run, n_envs, replicated=(1,), devices=devices))


def time_scan(params, n_envs: int, n_steps: int, repeats: int, devices: int = 1) -> float:
    run = scan_rollout(params, n_envs, n_steps, devices)
    keys = lambda r: jax.random.split(jax.random.PRNGKey(r), n_envs)  # noqa: E731
    jax.block_until_ready(run(keys(0), params))  # compile and warm up
    rates = []
    for r in range(repeats):
        k = jax.block_until_ready(keys(r + 1))
        t = time.perf_counter()
        jax.block_until_ready(run(k, params))
        rates.append(n_envs * n_steps / (time.perf_counter() - t))
    return statistics.median(rates)


def time_gym(scenario: str, n_steps: int, repeats: int) -> float:
    env = gymnasium.make(f"uavpath/{scenario}-v0")  # as users get it: with Gymnasium's wrappers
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
    ap.add_argument(
        "--devices", default=f"1,{os.cpu_count()}", help="device counts to split the envs over (one per core)"
    )
    ap.add_argument("--steps", type=int, default=0, help="scan length (default: ~2M env-steps)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--gym-steps", type=int, default=2000)
    ap.add_argument(
        "--async-dispatch",
        action="store_true",
        help="keep JAX's asynchronous CPU dispatch (the adapters otherwise switch it off)",
    )
    args = ap.parse_args()
    device_counts = sorted({int(d) for d in args.devices.split(",")})
    cpu.use_cores(max(device_counts))  # before JAX runs anything
    if args.async_dispatch:
        os.environ["JAX_CPU_ENABLE_ASYNC_DISPATCH"] = "1"  # the user's choice, which the adapters keep
    else:
        cpu.prefer_synchronous_dispatch()  # what creating an adapter does, here before anything runs
    print(
        f"# env throughput — {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, jax {jax.__version__}, backend {jax.default_backend()}, "
        f"{jax.local_device_count()} devices, "
        f"{'asynchronous' if jax.config.read('jax_cpu_enable_async_dispatch') else 'synchronous'} dispatch, "
        f"load average {os.getloadavg()[0]:.2f}\n"
    )
    sizes = [int(n) for n in args.envs.split(",")]
    columns = [f"N={n} (steps/s)" for n in sizes] + ["gym adapter (µs/step)", "trivial jit floor (µs)"]
    print("| scenario | devices | " + " | ".join(columns) + " |")
    print("|---|---:|" + "---:|" * (len(sizes) + 2))
    for name in args.scenarios.split(","):
        params = core.make_params(name)
        gym_us = time_gym(name, args.gym_steps, args.repeats)
        floor_us = time_floor(name, args.gym_steps, args.repeats)
        for d in device_counts:
            row = []
            for n in sizes:
                n_steps = args.steps or max(50, min(2000, 2_000_000 // n))
                used = sharding.device_share(n, d)
                rate = time_scan(params, n, n_steps, args.repeats, d)
                row.append(f"{rate:,.0f}" + ("" if used == d else f" ({used})"))
            gym = f"{gym_us:.1f} | {floor_us:.1f}" if d == device_counts[0] else " | "
            print(f"| {name} | {d} | " + " | ".join(row) + f" | {gym} |", flush=True)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
