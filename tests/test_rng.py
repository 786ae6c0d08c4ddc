"""uavpath.world.rng returns jax.random's numbers bit for bit."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavpath.world import rng

KEYS = [jax.random.PRNGKey(s) for s in (0, 1, 42, 2**31 - 1)] + list(
    jax.random.split(jax.random.PRNGKey(7), 3)
)


@pytest.mark.parametrize("num", [1, 2, 3, 32, 1025])
def test_split_equals_jax_random(num):
    for k in KEYS:
        np.testing.assert_array_equal(rng.split(k, num), jax.random.split(k, num))


@pytest.mark.parametrize("shape", [(1,), (7,), (3, 5), (2, 32, 2), (4096,)])
def test_bits_and_uniform_equal_jax_random(shape):
    for k in KEYS:
        np.testing.assert_array_equal(rng.bits(k, shape), jax.random.bits(k, shape))
        np.testing.assert_array_equal(rng.uniform(k, shape), jax.random.uniform(k, shape))
        np.testing.assert_array_equal(
            rng.uniform(k, shape, -1.0, 1.0), jax.random.uniform(k, shape, minval=-1.0, maxval=1.0)
        )


def test_equal_under_jit_and_vmap():
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    ours = jax.jit(jax.vmap(lambda k: (rng.split(k, 3), rng.uniform(k, (10,)))))(keys)
    theirs = jax.vmap(lambda k: (jax.random.split(k, 3), jax.random.uniform(k, (10,))))(keys)
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_bits_at_is_a_part_of_the_draw():
    k = jax.random.PRNGKey(11)
    full = jax.random.bits(k, (20, 32, 2))
    index = (jnp.arange(20)[:, None, None] * 32 + jnp.arange(5)[:, None]) * 2 + jnp.arange(2)
    np.testing.assert_array_equal(rng.bits_at(k, index.astype(jnp.uint32)), full[:, :5])


def test_uniform_is_in_range_and_uniform():
    u = np.asarray(rng.uniform(jax.random.PRNGKey(5), (200_000,)))
    assert u.min() >= 0.0 and u.max() < 1.0
    counts, _ = np.histogram(u, bins=20, range=(0, 1))
    expected = len(u) / 20
    chi2 = float(np.sum((counts - expected) ** 2 / expected))
    assert chi2 < 43.8  # 99.9% quantile of chi-square with 19 degrees of freedom


def test_typed_keys():
    k = jax.random.key(5)
    np.testing.assert_array_equal(
        jax.random.key_data(rng.split(k, 4)), jax.random.key_data(jax.random.split(k, 4))
    )
    np.testing.assert_array_equal(rng.uniform(k, (9,)), jax.random.uniform(k, (9,)))
    other = jax.random.key(5, impl="rbg")  # not threefry: handed to jax.random
    np.testing.assert_array_equal(rng.uniform(other, (9,)), jax.random.uniform(other, (9,)))
    np.testing.assert_array_equal(rng.bits(other, (9,)), jax.random.bits(other, (9,)))
    np.testing.assert_array_equal(
        jax.random.key_data(rng.split(other)), jax.random.key_data(jax.random.split(other))
    )
    with pytest.raises(TypeError, match="threefry"):
        rng.bits_at(other, jnp.arange(3, dtype=jnp.uint32))
