"""Spread a batch of environments over devices: on CPU, one JAX device per core.

XLA:CPU runs one program's fused loops on one core at a time; on the environment's shapes
its intra-op threads keep a second core busy for little (pinned to one core with ``taskset
-c 0``, ``benchmarks/env_throughput.py --devices 1`` makes about 90% of the env-steps/s).
Given one host device per core (:func:`uavpath.world.cpu.use_cores`), the environment axis can
instead be split across devices with ``shard_map``: every device steps its share of the
environments as its own program, side by side, about 2x on 2 cores.

    import uavpath.world.cpu, uavpath.world.sharding
    uavpath.world.cpu.use_cores()                     # first, before JAX runs anything
    step = uavpath.world.sharding.split_envs(jax.vmap(env.step, in_axes=(0, 0, 0, None)), 1024,
                                       replicated=(3,))

Environments are independent, so the split changes no result beyond float rounding: each
environment's values come from the same code on another device (XLA may round the last
bit differently at another batch size).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, PartitionSpec

AXIS = "envs"


def device_share(n_envs: int, devices: int | None = None) -> int:
    """How many devices :func:`split_envs` uses for ``n_envs``: the largest count up to
    ``devices`` (default: all local devices) that divides ``n_envs`` evenly."""
    limit = jax.local_device_count() if devices is None else devices
    if limit < 1 or limit > jax.local_device_count():
        raise ValueError(f"devices must be in [1, {jax.local_device_count()}], got {limit}")
    return max(d for d in range(1, limit + 1) if n_envs % d == 0)


def split_envs(
    fn: Callable[..., Any], n_envs: int, replicated: Sequence[int] = (), devices: int | None = None
) -> Callable[..., Any]:
    """``fn`` with its environment axis split evenly over local devices (``shard_map``).

    Args:
      fn: a function that treats environments independently. Every positional argument
        not listed in ``replicated``, and every output leaf, has the environment axis first
        (length ``n_envs`` outside; ``fn`` itself sees each device's share of it, so it must
        take sizes from its arguments' shapes, not from ``n_envs``).
      n_envs: the length of the environment axis.
      replicated: positions of the arguments every device gets whole (e.g. ``EnvParams``).
      devices: at most this many devices (default: all); see :func:`device_share`.

    Returns:
      A function with ``fn``'s signature and results. With one device it is ``fn`` itself.
    """
    d = device_share(n_envs, devices)
    if d == 1:
        return fn
    mesh = Mesh(np.asarray(jax.local_devices()[:d]), (AXIS,))

    def split(*args):
        specs = tuple(PartitionSpec() if i in replicated else PartitionSpec(AXIS) for i in range(len(args)))
        # check_vma off: the env's scans start from constant carries that would otherwise
        # need marking as varying per device; nothing here communicates across devices.
        return jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=PartitionSpec(AXIS), check_vma=False)(
            *args
        )

    return split
