"""How JAX runs on this machine's CPU. Both settings must be made before JAX runs anything.

* :func:`use_cores`: one XLA host device per core, so that :func:`uavpath.sharding.split_envs`
  (and ``UAVPathVectorEnv``) step each core's share of the environments side by side.
* :func:`synchronous_dispatch`: run every jitted call on the calling thread. JAX normally
  hands CPU work to a dispatch thread so that Python can run ahead; for a small call that
  is waited for at once, such as one Gymnasium step, the hand-off is most of the cost.

Neither changes a result. ``uavpath`` never sets them on import: they are process-wide.
"""

from __future__ import annotations

import os

import jax


def _before_start(option: str, value, have, what) -> None:
    """Set a JAX option that takes effect when the backend starts; once it has started, only
    check that it has ``value`` (JAX accepts some such updates late and ignores them)."""
    from jax._src import xla_bridge  # noqa: PLC0415 (JAX has no public "has it started")

    if not xla_bridge.backends_are_initialized():
        jax.config.update(option, value)
    elif have() != value:
        raise RuntimeError(
            f"JAX has already started with {what(have())}; call this right after `import jax`, "
            "before any JAX operation"
        )


def use_cores(n: int | None = None) -> int:
    """Ask XLA:CPU for ``n`` host devices (default: one per core); returns ``n``.

    Must be called before JAX runs its first operation: the count is fixed when the backend
    starts. Later it only succeeds if the backend already has ``n`` CPU devices.

    Raises:
      ValueError: ``n`` is not a positive integer.
      RuntimeError: JAX has already started with another number of devices.
    """
    if n is None:
        n = os.cpu_count() or 1
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    _before_start("jax_num_cpu_devices", n, _cpu_devices, lambda k: f"{k} CPU device(s), not {n}")
    return n


def _cpu_devices() -> int:
    return len(jax.local_devices(backend="cpu"))


def synchronous_dispatch() -> None:
    """Run jitted CPU calls on the calling thread (``jax_cpu_enable_async_dispatch=False``).

    Measured on 2 cores, a Gymnasium step of E4 took 62.7 µs with it and 144.3 µs without
    (``benchmarks/env_throughput.py`` with and without ``--sync-dispatch``, see the README).
    Long scans gain nothing.

    Raises:
      RuntimeError: JAX has already started with asynchronous dispatch.
    """
    _before_start(
        "jax_cpu_enable_async_dispatch",
        False,
        lambda: jax.config.read("jax_cpu_enable_async_dispatch"),
        lambda _: "asynchronous dispatch",
    )
