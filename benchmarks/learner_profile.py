"""Where one training step's time goes, at Table 1 settings (256-256, batch 128, buffer 2^17).

    python benchmarks/learner_profile.py [--steps 1000] [--repeats 5]

Each part runs alone as a jitted ``lax.scan`` of ``--steps`` iterations (so the figure is what
it costs inside the training scan, without dispatch), on a full 2^17 buffer of random
transitions, in this one process:

* the float32 matmul floor of one TD3 update: every ``dot_general`` in the jaxpr of
  ``td3.update`` (the actor branch weighted by 1/policy_delay), each timed alone at its own
  shapes, summed (:func:`matmul_floor`);
* ``td3.update`` on one fixed batch (the update without replay);
* uniform sample (gather of 128 rows), and prioritized sample + priority write-back
  (sum-tree descent, gather, importance weights, tree refresh), with random |δ|;
* one env step (E1, LIDAR, reward, autoreset) and one exploring action;
* the whole ``train_chunk`` step of ``td3`` and ``itd3`` (after the warm-up, so every step
  updates).

"rest" is the whole step minus its parts: the scan's bookkeeping, ``rb.add``, the conds, and
what XLA fails to overlap. Medians of ``--repeats``; the machine's load average is printed.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import os
import platform
import statistics
import time

import jax
import jax.extend
import jax.numpy as jnp
from jax import lax

from uavpath.agents import PRESETS, functional, loop, replay, td3


def _time(fn, *args, repeats: int) -> float:
    """Median seconds of ``fn(*args)`` (already jitted), after one compile call."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _dots(jaxpr, weight: float, delay: int, out: collections.Counter) -> collections.Counter:
    """``{(lhs shape, rhs shape, dimension numbers): times per update}`` of a jaxpr's dots.

    Dots inside a ``cond`` (TD3's actor step and target update) count ``1/delay`` times.
    """
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "dot_general":
            lhs, rhs = (v.aval for v in eqn.invars)
            out[(lhs.shape, rhs.shape, eqn.params["dimension_numbers"])] += weight
        for param in eqn.params.values():
            for sub in param if isinstance(param, (tuple, list)) else (param,):
                sub = getattr(sub, "jaxpr", sub)
                if isinstance(sub, jax.extend.core.Jaxpr):
                    _dots(sub, weight / delay if eqn.primitive.name == "cond" else weight, delay, out)
    return out


def matmul_floor(
    repeats: int = 5, config: td3.TD3Config = PRESETS["td3"], obs: int = 36, act: int = 4
) -> float:
    """Seconds of the float32 matmuls of one ``td3.update`` at ``config``'s shapes.

    Every ``dot_general`` of the update's jaxpr (forward, backward, target, actor; the actor
    branch weighted by ``1/policy_delay``) is timed alone in a ``lax.scan`` at its own shapes
    and dimension numbers, and the times are summed. An earlier floor timed a linear stand-in
    whose duplicate critic calls XLA merged (CSE) and whose backward pass collapsed to
    matrix-vector products; it gave 1.0-1.2 ms here, below what the real matmuls need.
    """
    key = jax.random.PRNGKey(0)
    b = config.batch_size
    batch = replay.Transition(
        jnp.zeros((b, obs)), jnp.zeros((b, act)), jnp.zeros(b), jnp.zeros((b, obs)), jnp.zeros(b, bool)
    )
    jaxpr = jax.make_jaxpr(td3.update)(td3.init(key, config, obs, act), batch, jnp.ones(b)).jaxpr
    total = 0.0
    for (lhs, rhs, dims), count in _dots(jaxpr, 1.0, config.policy_delay, collections.Counter()).items():
        # The left operand moves a little every iteration, so XLA cannot hoist the dot.
        body = lambda c, _, r, d=dims: (c * (1 + 1e-12 * lax.dot_general(c, r, d).ravel()[0]), None)  # noqa: E731
        loop_ = jax.jit(lambda a, r, body=body: lax.scan(lambda c, x: body(c, x, r), a, length=200)[0])
        total += count * _time(loop_, jax.random.normal(key, lhs), jax.random.normal(key, rhs),
                               repeats=repeats) / 200
    return total


def _filled_buffer(rb: replay.Replay, capacity: int, key) -> replay.ReplayState:
    k = jax.random.split(key, 4)
    data = replay.Transition(
        obs=jax.random.uniform(k[0], (capacity, 36)),
        action=jax.random.uniform(k[1], (capacity, 4), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], (capacity,)),
        next_obs=jax.random.uniform(k[3], (capacity, 36)),
        terminated=jnp.zeros((capacity,), bool),
    )
    state = rb.init(jax.tree.map(lambda x: x[0], data))
    return jax.jit(rb.add)(state, data)


def parts(steps: int, repeats: int) -> dict[str, float]:
    """Seconds per iteration of every part, keyed by name."""
    key = jax.random.PRNGKey(0)
    cap = replay.ReplayConfig().capacity
    cfg = PRESETS["td3"]
    agent = td3.init(key, cfg, 36, 4)
    uni, per = replay.uniform(cap), replay.make(PRESETS["itd3"].replay)
    buf_u, buf_p = _filled_buffer(uni, cap, key), _filled_buffer(per, cap, key)
    batch = uni.sample(buf_u, key, cfg.batch_size)[0]
    ones = jnp.ones(cfg.batch_size)

    def scan(body, init):
        return jax.jit(lambda c: jax.lax.scan(lambda c, _: (body(c), None), c, length=steps)[0])

    def update_only(a):
        return td3.update(a, batch, ones)[0]

    def uniform_sample(c):
        buf, k, acc = c
        k, k1 = jax.random.split(k)
        b = uni.sample(buf, k1, cfg.batch_size)[0]
        return buf, k, acc + b.reward[0]

    def per_sample_writeback(c):
        buf, k = c
        k, k1, k2 = jax.random.split(k, 3)
        _, idx, w = per.sample(buf, k1, cfg.batch_size)
        return per.update(buf, idx, jax.random.uniform(k2, (cfg.batch_size,)) * w), k

    env = functional.uavpath_env("E1")
    env_step = env.batched_step()
    carry = loop.init_carry(env, cfg, 0)

    def env_only(c):
        s, k, acc = c
        k, k1, k2 = jax.random.split(k, 3)
        a = jax.random.uniform(k1, (1, 4), minval=-1, maxval=1)
        obs, s, reward = env_step(jax.random.split(k2, 1), s, a, env.params)[:3]
        return s, k, acc + jnp.sum(obs) + jnp.sum(reward)  # keeps LIDAR and reward alive

    def act_only(c):
        obs, k = c
        k, k1 = jax.random.split(k)
        return obs + td3.act(agent, obs, k1, explore=True)[:, :1] * 1e-9, k

    out = {
        "matmul floor (one update)": matmul_floor(repeats),
        "td3.update alone": _time(scan(update_only, agent), agent, repeats=repeats) / steps,
        "uniform sample": _time(scan(uniform_sample, None), (buf_u, key, 0.0), repeats=repeats) / steps,
        "prioritized sample + write-back": _time(
            scan(per_sample_writeback, None), (buf_p, key), repeats=repeats
        ) / steps,
        "env step (E1)": _time(scan(env_only, None), (carry.env_state, key, 0.0), repeats=repeats) / steps,
        "exploring action": _time(scan(act_only, None), (carry.obs, key), repeats=repeats) / steps,
    }
    for algo in ("td3", "itd3"):
        c = dataclasses.replace(PRESETS[algo], learning_starts=0)
        carry = loop.init_carry(env, c, 0)
        carry = carry._replace(replay=_filled_buffer(replay.make(c.replay), cap, key))
        fn = jax.jit(lambda cr, c=c: loop.train_chunk(env, c, cr, steps)[0])
        out[f"whole step, {algo}"] = _time(fn, carry, repeats=repeats) / steps
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    load = os.getloadavg()[0]
    p = parts(args.steps, args.repeats)
    print(f"# learner profile — {platform.machine()}, {os.cpu_count()} cores, load {load:.1f} "
          f"-> {os.getloadavg()[0]:.1f}, jax {jax.__version__}\n")
    print("| part | µs per step |")
    print("|---|---:|")
    for name, s in p.items():
        print(f"| {name} | {s * 1e6:,.0f} |")
    floor = p["matmul floor (one update)"]
    for algo, sample in (("td3", "uniform sample"), ("itd3", "prioritized sample + write-back")):
        whole = p[f"whole step, {algo}"]
        rest = whole - p["td3.update alone"] - p[sample] - p["env step (E1)"] - p["exploring action"]
        print(f"\n{algo}: {1 / whole:,.0f} steps/s = {floor / whole:.0%} of the matmul floor; "
              f"rest (add, conds, scan) {rest * 1e6:,.0f} µs")


if __name__ == "__main__":
    main()
