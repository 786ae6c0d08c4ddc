"""Continuous collision of the UAV's substep segments with static and moving obstacles.

Each straight substep segment is swept against every obstacle inflated by the UAV radius;
moving obstacles are swept in their own frame, piece by piece between bounces, so no speed
lets the UAV pass through an obstacle.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uavpath.world import geometry
from uavpath.world.layout import obstacle_extent
from uavpath.world.params import Array, EnvParams, EnvState


def obstacle_track(xy: Array, vel: Array, times: Array, params: EnvParams):
    """Closed-form obstacle positions ``times`` seconds ahead, bouncing off the world boundary.

    Motion along ``move_axis`` between the footprint-touching walls ``lo`` and ``lo + L`` is
    free motion on a circle of length 2L folded in half, so no bounce is ever missed or
    accumulates error. Works in the unfolded coordinate ``w``, which grows at ``|v|``.

    Args:
      xy, vel: (N, 2) current positions and velocities.
      times: (T,) non-negative offsets in seconds.

    Returns:
      ``(xy (T, N, 2), vel (T, N, 2), w (T, N), length L (N,))``.
    """
    ax = params.move_axis
    ext = obstacle_extent(params)[:, ax]
    lo, hi = ext, params.world[ax] - ext
    length = jnp.maximum(hi - lo, 1e-6)
    x, v = xy[:, ax], vel[:, ax]
    forward = v >= 0
    w = jnp.where(forward, x - lo, hi - x) + jnp.abs(v) * times[:, None]
    u = jnp.mod(w, 2 * length)
    fold = length - jnp.abs(u - length)  # distance from the start wall, in [0, L]
    x_t = jnp.where(v == 0, x, jnp.where(forward, lo + fold, hi - fold))  # exact when still
    v_t = jnp.where(u < length, v, -v)
    xy_t = jnp.broadcast_to(xy, (times.shape[0],) + xy.shape).at[..., ax].set(x_t)
    vel_t = jnp.broadcast_to(vel, (times.shape[0],) + vel.shape).at[..., ax].set(v_t)
    return xy_t, vel_t, w, length


def _entry_kernel(
    ox,
    oy,
    oz,
    dx,
    dy,
    dz,
    cx,
    cy,
    scale,
    offset,
    box_base,
    cyl_radius,
    cyl_height,
    box_half,
    uav_radius,
    batched=False,
):
    """:func:`_first_entry` written to broadcast over trailing batch axes (see
    :func:`uavpath.world.geometry.batch_last`). Shapes, with ``M`` either 1 (shared by every
    obstacle) or ``N``: ``ox … dz (K, M, *B)``, ``cx, cy (K', N, *B)``, ``scale, offset
    (K, M, *B)``, ``box_base (Nb, *B)``, ``cyl_radius, cyl_height (Nc, *B)``, ``box_half
    (Nb, 3, *B)``, ``uav_radius (*B)`` → ``(K, *B)``.

    The slab method and the disc quadratic of :mod:`uavpath.world.geometry`, with the reciprocals
    of the direction computed once per segment, not a division per segment–obstacle pair.
    Where every obstacle shares the segments, a batch
    scans over obstacles with a running minimum; otherwise the obstacles are an axis, then
    a min.
    """
    nc = cyl_radius.shape[0]
    r = uav_radius[None]

    shared = ox.shape[1] == 1  # one segment per substep for every obstacle (none moves)
    # Everything about a segment that does not depend on the obstacle, computed once.
    inv = geometry.reciprocal
    per_pair = (
        ox,
        oy,
        oz,
        dx,
        dy,
        inv(dx),
        inv(dy),
        inv(dz),
        *geometry.disc_terms(dx, dy),
        scale,
        offset,
    )

    def entry(t_in, t_out, scale, offset):
        u = geometry.segment_entry(t_in, t_out)
        return jnp.where(u < jnp.inf, offset + scale * u, jnp.inf)  # not inf · 0 = NaN

    def cyl(ox, oy, oz, dx, dy, inv_dx, inv_dy, inv_dz, a, inv_a, level, scale, offset, cx, cy, rad, h):
        del inv_dx, inv_dy
        r_in, r_out = geometry.disc_interval(ox - cx, oy - cy, dx, dy, rad + r, (a, inv_a, level))
        z_in, z_out = geometry.slab(oz, inv_dz, -r, h + r)
        return entry(jnp.maximum(r_in, z_in), jnp.minimum(r_out, z_out), scale, offset)

    def box(
        ox, oy, oz, dx, dy, inv_dx, inv_dy, inv_dz, a, inv_a, level, scale, offset, cx, cy, base, hx, hy, hz
    ):
        del dx, dy, a, inv_a, level
        x_in, x_out = geometry.slab(ox, inv_dx, cx - hx - r, cx + hx + r)
        y_in, y_out = geometry.slab(oy, inv_dy, cy - hy - r, cy + hy + r)
        z_in, z_out = geometry.slab(oz, inv_dz, base - r, base + 2 * hz + r)
        t_in = jnp.maximum(jnp.maximum(x_in, y_in), z_in)
        t_out = jnp.minimum(jnp.minimum(x_out, y_out), z_out)
        return entry(t_in, t_out, scale, offset)

    cyl_obs = (cx[:, :nc], cy[:, :nc], cyl_radius[None], cyl_height[None])
    box_obs = (cx[:, nc:], cy[:, nc:], box_base[None], *(box_half[None, :, i] for i in range(3)))
    k_shape = jnp.broadcast_shapes(*(v.shape[:1] + v.shape[2:] for v in per_pair + (cx,)))
    best = jnp.full(k_shape, jnp.inf)
    for fn, obs, lo, n in ((cyl, cyl_obs, 0, nc), (box, box_obs, nc, box_base.shape[0])):
        if n == 0:
            continue
        if batched and shared:
            # A scan over obstacles: the segments are derived once, outside the loop, whose
            # body is one fused loop over substeps × environments.
            def body(acc, x, fn=fn):
                return jnp.minimum(acc, fn(*(v[:, 0] for v in per_pair), *x)), None

            best, _ = jax.lax.scan(body, best, tuple(jnp.moveaxis(v, 1, 0) for v in obs))
        else:  # obstacles as axis 1 of every pair (measured faster with a segment per pair)
            pair = per_pair if shared else [v[:, lo : lo + n] for v in per_pair]
            best = jnp.minimum(best, jnp.min(fn(*pair, *obs), axis=1))
    return best


_entry_batched = geometry.batch_last(_entry_kernel)


def _first_entry(o, d, center, scale, offset, box_base, params: EnvParams) -> Array:
    """Earliest entry (K,) of K straight relative segments into any obstacle.

    Segment k starts at ``o[k]`` and moves by ``d[k]`` relative to the obstacles, whose
    horizontal centres are ``center[k]`` (all obstacles are inflated by the UAV radius);
    an entry at fraction ``u`` of segment k counts as ``offset[k] + scale[k] · u``.
    ``o`` and ``d`` are sequences of their x, y, z coordinate arrays, each (K, M); ``center``
    of its x, y ones, each (K or 1, N); ``scale, offset`` are (K, M). ``M = 1`` when every
    obstacle shares a segment, ``M = N`` otherwise. ``inf`` where none is hit.

    Coordinates come as separate arrays, not a trailing axis of 3, to keep every array that
    XLA materialises for one environment at most 512 bytes: beyond that, XLA:CPU runs the
    step's kernels concurrently on its thread pool, and a single environment's step then
    costs about 3x more (measured by ``benchmarks/env_throughput.py --envs 1`` on E8).
    """
    return _entry_batched(
        *o,
        *d,
        *center,
        scale,
        offset,
        box_base,
        params.cyl_radius,
        params.cyl_height,
        params.box_half,
        jnp.asarray(params.uav_radius, jnp.float32),
    )


def collision_times(p: Array, state: EnvState, times: Array, params: EnvParams):
    """Earliest entry fraction of each substep segment into any obstacle.

    Args:
      p: (K + 1, 3) UAV positions at the substep boundaries ``times`` (K + 1,).

    Returns:
      ``(t (K,), xy (N, 2), vel (N, 2))``: entry fractions (inf for none) and the obstacles'
      positions and velocities at the end of the control period.
    """
    n_sub = params.substeps
    p0, p1 = p[:-1, :, None], p[1:, :, None]  # (K, 3, 1)
    if params.n_moving == 0:  # one segment per substep, shared by every obstacle
        one = jnp.ones((n_sub, 1))
        t = _first_entry(
            [p0[:, i] for i in range(3)],
            [p1[:, i] - p0[:, i] for i in range(3)],
            [state.obstacle_xy[None, :, i] for i in range(2)],
            one,
            jnp.zeros_like(one),
            state.box_base,
            params,
        )
        return t, state.obstacle_xy, state.obstacle_vel
    xy_t, vel_t, w, length = obstacle_track(state.obstacle_xy, state.obstacle_vel, times, params)
    # A bounce inside substep k splits the relative motion into two straight pieces at s.
    n0, n1 = jnp.floor(w[:-1] / length), jnp.floor(w[1:] / length)
    bounced = n1 > n0
    span = jnp.where(bounced, w[1:] - w[:-1], 1.0)
    s = jnp.where(bounced, (n1 * length - w[:-1]) / span, 1.0)  # (K, N)
    ax = params.move_axis
    ext = obstacle_extent(params)[:, ax]
    wall = jnp.where(jnp.mod(n1, 2) == 1, params.world[ax] - ext, ext)
    forward = state.obstacle_vel[:, ax] >= 0
    wall = jnp.where(forward, wall, params.world[ax] - wall)
    # Per coordinate, (K, N) each (see _first_entry): obstacle centres at the substep start,
    # at the bounce and at the end; the UAV at the start and at the bounce.
    c0 = [xy_t[:-1, :, i] for i in range(2)]
    c1 = [xy_t[1:, :, i] for i in range(2)]
    cb = [jnp.where(bounced, wall, c1[i]) if i == ax else c1[i] for i in range(2)]
    u0 = [jnp.broadcast_to(p0[:, i], s.shape) for i in range(3)]
    us = [p0[:, i] + s * (p1[:, i] - p0[:, i]) for i in range(3)]
    # Relative displacement of each piece: the UAV's minus the obstacle's (none in z).
    d1 = [us[i] - p0[:, i] - (cb[i] - c0[i] if i < 2 else 0.0) for i in range(3)]
    d2 = [p1[:, i] - us[i] - (c1[i] - cb[i] if i < 2 else 0.0) for i in range(3)]
    t = jnp.minimum(
        _first_entry(u0, d1, c0, s, jnp.zeros_like(s), state.box_base, params),
        _first_entry(us, d2, cb, 1 - s, s, state.box_base, params),
    )
    return t, xy_t[-1], vel_t[-1]


def exit_times(p0: Array, p1: Array, params: EnvParams) -> Array:
    """Fraction (K,) at which each segment leaves the world box and flight band (inf if never).

    With ``band_exit="clamp"`` the band is no exit (the dynamics hold the UAV inside it).
    """
    if params.band_exit == "clamp":
        lo = jnp.stack([0.0, 0.0, -1e9])
        hi = jnp.stack([params.world[0], params.world[1], 1e9])
    else:
        lo = jnp.stack([0.0, 0.0, params.band[0]])
        hi = jnp.stack([params.world[0], params.world[1], params.band[1]])
    _, t_out = geometry.box_interval(p0, p1 - p0, lo, hi)
    inside0 = jnp.all((p0 >= lo) & (p0 <= hi), axis=-1)
    return jnp.where(~inside0, 0.0, jnp.where(t_out < 1.0, jnp.maximum(t_out, 0.0), jnp.inf))
