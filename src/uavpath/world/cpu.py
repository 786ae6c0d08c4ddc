"""How JAX runs on this machine's CPU. Both settings must be made before JAX runs anything.

* :func:`use_cores`: one XLA host device per core, so that :func:`uavpath.world.sharding.split_envs`
  (and ``UAVPathVectorEnv``) step each core's share of the environments side by side.
* :func:`synchronous_dispatch`: run every jitted call on the calling thread. JAX normally
  hands CPU work to a dispatch thread so that Python can run ahead; for a small call that
  is waited for at once, such as one Gymnasium step, the hand-off is most of the cost.

Neither changes a result. ``uavpath`` never sets them on import: they are process-wide.
The Gymnasium adapters call :func:`prefer_synchronous_dispatch` when they are created, which
makes dispatch synchronous only if JAX has not started yet and the user has not chosen
(``JAX_CPU_ENABLE_ASYNC_DISPATCH`` unset).
"""

from __future__ import annotations

import os

import jax


def _started() -> bool:
    from jax._src import xla_bridge  # noqa: PLC0415 (JAX has no public "has it started")

    return xla_bridge.backends_are_initialized()


def _before_start(option: str, value, have, what) -> None:
    """Set a JAX option that takes effect when the backend starts; once it has started, only
    check that it has ``value`` (JAX accepts some such updates late and ignores them)."""
    if not _started():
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

    Long scans gain nothing; for the step of one environment it is most of the cost (see
    :func:`prefer_synchronous_dispatch`).

    Raises:
      RuntimeError: JAX has already started with asynchronous dispatch.
    """
    _before_start(
        "jax_cpu_enable_async_dispatch",
        False,
        lambda: jax.config.read("jax_cpu_enable_async_dispatch"),
        lambda _: "asynchronous dispatch",
    )


_ASYNC_ENV = "JAX_CPU_ENABLE_ASYNC_DISPATCH"


def prefer_synchronous_dispatch() -> bool:
    """:func:`synchronous_dispatch` unless JAX has started or the user chose; returns whether
    dispatch is synchronous.

    The user chooses by setting ``JAX_CPU_ENABLE_ASYNC_DISPATCH`` in the environment (JAX's
    own variable for this option): then nothing changes. ``UAVPathEnv`` and
    ``UAVPathVectorEnv`` call this when they are created, because they wait for each step's
    result at once: asynchronous dispatch buys them nothing and costs a thread hand-off per
    step (the README's Speed section has the figures: ``benchmarks/env_throughput.py`` with
    and without ``--async-dispatch``). Other JAX code in the process then also runs
    synchronously on CPU; no result changes.
    """
    if _ASYNC_ENV not in os.environ and not _started():
        jax.config.update("jax_cpu_enable_async_dispatch", False)
    return not jax.config.read("jax_cpu_enable_async_dispatch")
