"""Obstacle layouts: uniform random sequential placement without overlap (section V-B)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.world import geometry, rng
from uavpath.world.params import Array, EnvParams

PARK = -1.0e4  # where an obstacle that could not be placed is put: far outside the world
# Placement tries per obstacle. Of 100k E4 layouts (check_placeable with trials=20000,
# seeds 0-4), 1 fails with 32 tries and 0.57% with the first 16.
CANDIDATES = 32
# Up to this many obstacles the placement loop is unrolled (fastest for the presets' few
# obstacles); beyond, a lax.fori_loop places them: an unrolled loop's graph grows with N² and
# compiling it for 256 obstacles took minutes. Both give the same layout.
UNROLL_MAX = 32


def _footprints(params: EnvParams) -> tuple[Array, Array]:
    """Horizontal footprint of every obstacle as (half extents (N, 2), corner radius (N,))."""
    half = jnp.concatenate([jnp.zeros((params.n_cylinders, 2)), params.box_half[:, :2]])
    radius = jnp.concatenate([params.cyl_radius, jnp.zeros(params.n_boxes)])
    return half, radius


def obstacle_extent(params: EnvParams) -> Array:
    """(N, 2) half-width of every obstacle's footprint along x and y."""
    half, radius = _footprints(params)
    return half + radius[:, None]


def sample_layout(key: Array, params: EnvParams, tries: int = CANDIDATES) -> tuple[Array, Array, Array]:
    """Place every obstacle uniformly at random without overlap, sequentially.

    Each obstacle tries ``CANDIDATES`` uniform positions inside the world and takes the
    first that keeps ``obstacle_gap`` from every obstacle already placed and
    ``region_margin`` from the start and goal regions. Box base heights are uniform in
    ``[band_low, world_height − height]`` ("positioned in mid-air"). With ``tries`` below
    ``CANDIDATES`` only the first ``tries`` of each sequence are looked at: the same layout
    when ``ok``, since the candidates are the same numbers.

    Returns:
      ``(xy (N, 2), box_base (Nb,), ok ())``; an obstacle with no free candidate is parked far
      outside the world and ``ok`` is False (scenario validation makes this practically
      impossible for accepted scenarios; :func:`check_placeable` measures it).
    """
    n = params.n_obstacles
    half, radius = _footprints(params)
    extent = half + radius[:, None]
    zones_c = jnp.stack([(params.start_lo + params.start_hi)[:2], (params.goal_lo + params.goal_hi)[:2]]) / 2
    zones_h = jnp.stack([(params.start_hi - params.start_lo)[:2], (params.goal_hi - params.goal_lo)[:2]]) / 2
    k_xy, k_z = rng.split(key)

    # Everything that does not depend on the obstacles already placed is computed up front,
    # for all obstacles at once; the sequential loop is left with the pairwise gaps only,
    # since a reset is latency-bound. The draws come from uavpath.world.rng: jax.random's numbers
    # without the loop XLA:CPU runs its hash in, which had cost half of a reset.
    index = (jnp.arange(n)[:, None, None] * CANDIDATES + jnp.arange(tries)[:, None]) * 2 + jnp.arange(2)
    u = rng.unit_float(rng.bits_at(k_xy, index.astype(jnp.uint32)))  # rng.uniform(k_xy, (n·32·2,))[index]
    lo, hi = extent, params.world[:2] - extent  # (N, 2)
    cands = lo[:, None] + u * (hi - lo)[:, None]  # (N, K, 2)
    gap_zone = geometry.footprint_gap(
        cands[:, :, None], half[:, None, None], radius[:, None, None], zones_c, zones_h, 0.0
    )  # (N, K, 2)
    zone_free = jnp.all(gap_zone >= params.region_margin, axis=-1)  # (N, K)

    # Obstacle i checks only the i placed before it: static slices in an unrolled loop, or a
    # mask over all N in a fori_loop (the same gaps, so the same choice).
    if n <= UNROLL_MAX:
        xy = jnp.zeros((0, 2), jnp.float32)
        oks = [jnp.ones((), bool)]
        for i in range(n):
            gap_obs = geometry.footprint_gap(
                cands[i, :, None], half[i], radius[i], xy[None], half[None, :i], radius[None, :i]
            )  # (K, i)
            free = jnp.all(gap_obs >= params.obstacle_gap, axis=1) & zone_free[i]
            first = jnp.argmax(free)
            oks.append(free[first])
            # An obstacle without a free candidate is parked far outside, where it conflicts with none.
            xy = jnp.concatenate([xy, jnp.where(free[first], cands[i, first], PARK)[None]])
        ok = jnp.all(jnp.stack(oks))
    else:
        def place(i, carry):
            xy, ok = carry
            gap_obs = geometry.footprint_gap(
                cands[i, :, None], half[i], radius[i], xy[None], half[None], radius[None]
            )  # (K, N)
            free = jnp.all((gap_obs >= params.obstacle_gap) | (jnp.arange(n) >= i), axis=1) & zone_free[i]
            first = jnp.argmax(free)
            return xy.at[i].set(jnp.where(free[first], cands[i, first], PARK)), ok & free[first]

        xy, ok = jax.lax.fori_loop(0, n, place, (jnp.zeros((n, 2), jnp.float32), jnp.ones((), bool)))
    box_h = 2 * params.box_half[:, 2]
    base_lo = jnp.broadcast_to(params.band[0], box_h.shape)
    base_hi = params.world[2] - box_h
    box_base = base_lo + rng.uniform(k_z, box_h.shape) * (base_hi - base_lo)
    return xy, box_base, ok


def check_placeable(params: EnvParams, trials: int = 256, seed: int = 0, tries: int = CANDIDATES) -> float:
    """Fraction of ``trials`` sampled layouts in which every obstacle found a place within
    ``tries`` candidates (see :func:`sample_layout`)."""
    keys = jax.random.split(jax.random.PRNGKey(seed), trials)
    oks = jax.jit(jax.vmap(lambda k: sample_layout(k, params, tries)[2]))(keys)
    return float(np.mean(np.asarray(oks)))
