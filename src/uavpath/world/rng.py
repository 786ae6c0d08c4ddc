"""``jax.random``'s own numbers, computed as straight-line code that XLA:CPU fuses.

On CPU, JAX compiles its Threefry-2x32 hash as a loop of five iterations, each copying the
loop state, so at the small shapes of a reset (a few thousand numbers for a handful of
environments) the hash costs more than all the geometry. The functions here compute the
same hash with its 20 rounds unrolled, which XLA fuses into the code that uses the numbers.

They return exactly what ``jax.random.split``, ``jax.random.bits`` (32-bit) and
``jax.random.uniform`` (float32) return for the same raw ``uint32[2]`` key under JAX's
default ``jax_threefry_partitionable=True`` (``tests/test_rng.py`` checks bit equality), so
a seed gives the same episodes whichever is used. Typed keys (``jax.random.key``) of the
threefry implementation work too; keys of other implementations go to ``jax.random``.
Counts must stay below 2**32.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))  # Salmon et al. (2011), Threefry-2x32
_PARITY = np.uint32(0x1BD11BDA)


def _rotl(x: jax.Array, r: int) -> jax.Array:
    return (x << np.uint32(r)) | (x >> np.uint32(32 - r))


def threefry(key: jax.Array, counts: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Threefry-2x32 (20 rounds) of the counter pairs ``(0, counts)`` under ``key`` (2,)."""
    k0, k1 = key[0], key[1]
    ks = (k0, k1, k0 ^ k1 ^ _PARITY)
    x0 = jnp.zeros_like(counts) + ks[0]  # the high word of every count is 0
    x1 = counts + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x0 = x0 + x1
            x1 = _rotl(x1, r) ^ x0
        x0 = x0 + ks[(i + 1) % 3]
        x1 = x1 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x0, x1


def _typed(key: jax.Array) -> bool:
    return jnp.issubdtype(key.dtype, jax.dtypes.prng_key)


def _raw(key: jax.Array) -> jax.Array | None:
    """The uint32[2] data of a raw or typed threefry key; None for another PRNG's key."""
    if not _typed(key):
        return key
    return jax.random.key_data(key) if str(jax.random.key_impl(key)) == "threefry2x32" else None


def split(key: jax.Array, num: int = 2) -> jax.Array:
    """``jax.random.split(key, num)``: ``num`` new keys, (num, 2) uint32 for a raw key."""
    raw = _raw(key)
    if raw is None:
        return jax.random.split(key, num)
    new = jnp.stack(threefry(raw, jnp.arange(num, dtype=jnp.uint32)), axis=-1)
    return jax.random.wrap_key_data(new, impl="threefry2x32") if _typed(key) else new


def bits(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """``jax.random.bits(key, shape)``: uniform uint32 of ``shape``."""
    if _raw(key) is None:
        return jax.random.bits(key, shape)
    return bits_at(key, jnp.arange(math.prod(shape), dtype=jnp.uint32).reshape(shape))


def bits_at(key: jax.Array, index: jax.Array) -> jax.Array:
    """The entries at flat positions ``index`` (uint32) of ``bits(key, shape)``, for any
    ``shape`` with more entries: a part of a draw without computing the rest."""
    raw = _raw(key)
    if raw is None:
        raise TypeError(f"bits_at needs a threefry key, got {jax.random.key_impl(key)}")
    x0, x1 = threefry(raw, index)
    return x0 ^ x1


def unit_float(bits: jax.Array) -> jax.Array:
    """uint32 bits → float32 in [0, 1), as ``jax.random.uniform`` maps them."""
    mantissa = (bits >> np.uint32(9)) | np.uint32(0x3F800000)  # a float in [1, 2)
    return jax.lax.bitcast_convert_type(mantissa, jnp.float32) - np.float32(1.0)


def uniform(key: jax.Array, shape: tuple[int, ...], minval: float = 0.0, maxval: float = 1.0) -> jax.Array:
    """``jax.random.uniform(key, shape, float32, minval, maxval)``: float32 in [minval, maxval)."""
    if _raw(key) is None:
        return jax.random.uniform(key, shape, jnp.float32, minval, maxval)
    lo, hi = np.float32(minval), np.float32(maxval)
    return jnp.maximum(lo, unit_float(bits(key, shape)) * (hi - lo) + lo)
