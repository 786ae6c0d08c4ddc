"""The 14-ray LIDAR of section IV-A: exact analytic ray casting against every obstacle.

Seven rays fan out in the horizontal plane over [−90°, 90°] around the heading (``d_1`` …
``d_7``, right to left) and seven in the heading's vertical plane over [−90°, 90°] of
elevation (``d_8`` … ``d_14``, down to up), 30° apart. The forward ray is shared:
``d_4 = d_11`` (Fig. 3–4). A ray that meets nothing within ``lidar_range`` reports the range.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.world import geometry
from uavpath.world.params import EnvParams, EnvState

N_RAYS = 14
# numpy, not jnp: importing uavpath must not start the JAX backend (see uavpath.world.cpu).
ANGLES = np.deg2rad(np.arange(-90.0, 91.0, 30.0)).astype(np.float32)  # (7,)


def directions(yaw: jnp.ndarray) -> jnp.ndarray:
    """Unit directions of the 14 rays for a UAV heading ``yaw``: (14, 3)."""
    azimuth = yaw + ANGLES
    horizontal = jnp.stack([jnp.cos(azimuth), jnp.sin(azimuth), jnp.zeros(7)], axis=-1)
    fwd = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    vertical = jnp.concatenate([jnp.cos(ANGLES)[:, None] * fwd[None], jnp.sin(ANGLES)[:, None]], axis=-1)
    return jnp.concatenate([horizontal, vertical])


# Per-ray constants, exact (cos 90° is 0, not 6e-17). The horizontal fan rotates the heading
# by θ; the vertical-plane rays other than the shared forward one have elevation φ.
_S3 = np.sqrt(3.0) / 2
_COS_H = np.array([0.0, 0.5, _S3, 1.0, _S3, 0.5, 0.0], np.float32)  # cos θ, θ = −90° … 90°
_SIN_H = np.array([-1.0, -_S3, -0.5, 0.0, 0.5, _S3, 1.0], np.float32)
_FORWARD = 3  # θ = 0: the horizontal forward ray d_4 (= d_11)
_V_UNIQUE = (0, 1, 2, 4, 5, 6)  # vertical-plane rays other than the shared forward one
# 1/cos φ and 1/sin φ of those rays; the straight-down and straight-up rays (cos φ = 0) have
# no horizontal motion and take the footprint test instead of 1/cos φ.
_SEC_V = np.array([1.0, 2.0, 1 / _S3, 1 / _S3, 2.0, 1.0], np.float32)  # 1: unused
_UPRIGHT = np.array([True, False, False, False, False, True])
_CSC_V = (1 / _SIN_H[list(_V_UNIQUE)]).astype(np.float32)


def _cast_kernel(pos, yaw, xy, box_base, cyl_radius, cyl_height, box_half, max_range, batched,
                 per_obstacle=False):
    """The 13 distinct distances, written to broadcast over trailing batch axes (see
    :func:`uavpath.world.geometry.batch_last`): ``pos (3, *B)``, ``yaw (*B)``, ``xy (N, 2, *B)``,
    ``box_base (Nb, *B)``, ``cyl_radius, cyl_height (Nc, *B)``, ``box_half (Nb, 3, *B)``,
    ``max_range (*B)`` → ``(h (7, *B), v (6, *B))`` (ground not included).

    With ``per_obstacle`` (one environment only) each obstacle's own distances instead,
    unclipped (inf where the ray misses it): ``(h (7, N), v (6, N))``, cylinders first.

    Exact analytic casting, organised so that most work is shared between rays:

    * every horizontal ray ``u = cos θ·fwd + sin θ·left`` meets a cylinder where
      ``t² + 2t(rel·u) + |rel|² − r² = 0``, and ``rel·u = cos θ (rel·fwd) + sin θ (rel·left)``:
      two projections per obstacle serve all seven rays; a box's slabs use reciprocals of
      the ray components computed once per environment, not a division per ray–obstacle pair;
    * every other vertical-plane ray ``(cos φ·fwd, sin φ)`` moves horizontally along the
      forward line at rate ``cos φ``, so its interval inside the footprint is the forward
      horizontal ray's interval divided by ``cos φ``, intersected with the obstacle's z slab.

    For a batch the obstacles are a ``lax.scan`` whose body is one fused loop over rays ×
    environments (broadcasting over an obstacle axis instead made XLA:CPU recompute
    per-environment values for every ray–obstacle pair); for one environment they are an
    axis (rays × obstacles, then a min: few fusions, little dispatch).
    """
    nb = yaw.ndim
    nc = cyl_radius.shape[0]
    const = lambda v: jnp.asarray(v).reshape(v.shape + (1,) * nb)  # noqa: E731
    cos_h, sin_h, sec_v, csc_v, upright = map(const, (_COS_H, _SIN_H, _SEC_V, _CSC_V, _UPRIGHT))
    ox, oy, oz = pos[0], pos[1], pos[2]
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    ux, uy = cos_h * c - sin_h * s, cos_h * s + sin_h * c  # (7, *B) horizontal ray directions
    inv_ux, inv_uy = geometry.reciprocal(ux), geometry.reciprocal(uy)

    # One environment: the obstacles become a trailing axis of every pair. A batch: a scan.
    ray = (lambda v: v[:, None]) if not batched else (lambda v: v)  # noqa: E731
    cos_h, sin_h, sec_v, csc_v, upright, inv_ux, inv_uy = map(
        ray, (cos_h, sin_h, sec_v, csc_v, upright, inv_ux, inv_uy)
    )
    if batched:
        fold = jnp.minimum
    elif per_obstacle:
        fold = lambda b, t: t  # noqa: E731 (every obstacle's distances, folded by nobody)
    else:
        fold = lambda b, t: jnp.minimum(b, jnp.min(t, axis=1, initial=jnp.inf))  # noqa: E731

    def nearest(valid, t_in):
        """Distance to a hit (the ray may start inside: 0), inf for none."""
        return jnp.where(valid, jnp.maximum(t_in, 0.0), jnp.inf)

    def vertical_fan(f_in, f_out, f_hit, z_lo, z_hi):
        """The six other vertical-plane rays from the forward line's footprint interval."""
        above = (f_in <= 0) & (f_out >= 0)  # the UAV is over the footprint (closed)
        xy_in = jnp.where(upright, jnp.where(above, -jnp.inf, jnp.inf), f_in * sec_v)
        xy_out = jnp.where(upright, jnp.where(above, jnp.inf, -jnp.inf), f_out * sec_v)
        t1, t2 = (z_lo - oz) * csc_v, (z_hi - oz) * csc_v
        t_in = jnp.maximum(xy_in, jnp.minimum(t1, t2))
        t_out = jnp.minimum(xy_out, jnp.maximum(t1, t2))
        return nearest(f_hit & (t_in <= t_out) & (t_out >= 0), t_in)

    def cyl(best, ob):
        cx, cy, r, h = ob
        rx, ry = ox - cx, oy - cy
        along, across = rx * c + ry * s, ry * c - rx * s  # rel · fwd, rel · left
        cc = rx * rx + ry * ry - r * r
        # Horizontal rays (|u| = 1): the level z = oz must cross the cylinder, 0 <= oz <= h.
        half_b = cos_h * along + sin_h * across
        disc = half_b * half_b - cc
        root = jnp.sqrt(jnp.maximum(disc, 0.0))
        level = (oz >= 0.0) & (oz <= h)
        dh = nearest((disc >= 0) & (root - half_b >= 0) & level, -half_b - root)
        # The forward line's radial interval, for the vertical-plane rays.
        disc_f = along * along - cc
        root_f = jnp.sqrt(jnp.maximum(disc_f, 0.0))
        dv = vertical_fan(-along - root_f, -along + root_f, disc_f >= 0, 0.0, h)
        return (fold(best[0], dh), fold(best[1], dv)), None

    def box(best, ob):
        bx, by, base, hx, hy, hz = ob
        top = base + 2 * hz
        x_in, x_out = geometry.slab(ox, inv_ux, bx - hx, bx + hx)
        y_in, y_out = geometry.slab(oy, inv_uy, by - hy, by + hy)
        t_in, t_out = jnp.maximum(x_in, y_in), jnp.minimum(x_out, y_out)
        level = (oz >= base) & (oz <= top)
        dh = nearest((t_in <= t_out) & (t_out >= 0) & level, t_in)
        dv = vertical_fan(t_in[_FORWARD], t_out[_FORWARD], True, base, top)
        return (fold(best[0], dh), fold(best[1], dv)), None

    b = jnp.broadcast_shapes(
        pos.shape[1:],
        yaw.shape,
        xy.shape[2:],
        box_base.shape[1:],
        cyl_radius.shape[1:],
        cyl_height.shape[1:],
        box_half.shape[2:],
        max_range.shape,
    )
    best = (jnp.full((7,) + b, jnp.inf), jnp.full((6,) + b, jnp.inf))
    cyl_args = (xy[:nc, 0], xy[:nc, 1], cyl_radius, cyl_height)
    box_args = (xy[nc:, 0], xy[nc:, 1], box_base, box_half[:, 0], box_half[:, 1], box_half[:, 2])
    if per_obstacle:
        (ch, cv), _ = cyl(best, cyl_args)
        (bh, bv), _ = box(best, box_args)
        return jnp.concatenate([ch, bh], axis=1), jnp.concatenate([cv, bv], axis=1)
    if batched:
        best, _ = jax.lax.scan(cyl, best, cyl_args)
        best, _ = jax.lax.scan(box, best, box_args)
    else:
        best, _ = cyl(best, cyl_args)
        best, _ = box(best, box_args)
    rng = max_range[None]
    return jnp.minimum(best[0], rng), jnp.minimum(best[1], rng)


def _ground(pos, yaw):
    """Distances (m) along the three downward rays of the vertical fan to the ground z <= 0."""
    csc_down = jnp.asarray(_CSC_V[:3]).reshape((3,) + (1,) * yaw.ndim)
    return jnp.maximum(-pos[2][None] * csc_down, 0.0)


def _fourteen(h, v):
    """The 14 rays in order (d_1 … d_14) from the horizontal fan ``h`` and the six other
    vertical-plane rays ``v`` (the forward ray d_4 is d_11)."""
    return jnp.concatenate([h, v[:3], h[3:4], v[3:]])


def _cast_full(
    pos, yaw, xy, box_base, cyl_radius, cyl_height, box_half, max_range, sees_ground, batched=False
):
    dh, dv = _cast_kernel(pos, yaw, xy, box_base, cyl_radius, cyl_height, box_half, max_range, batched)
    if sees_ground:  # the ground z <= 0, below the three downward rays
        t_ground = _ground(pos, yaw)
        dv = jnp.concatenate([jnp.minimum(dv[:3], t_ground), dv[3:]])
    return _fourteen(dh, dv)


_cast_batched = {
    g: geometry.batch_last(lambda *a, g=g, **kw: _cast_full(*a, sees_ground=g, **kw))  # type: ignore[misc]  # why: mypy can't tell *a stops before sees_ground
    for g in (False, True)
}


def hit_obstacle(state: EnvState, params: EnvParams) -> jnp.ndarray:
    """Which obstacle each of the 14 rays of :func:`cast` returns from: its index in
    ``state.obstacle_xy`` (cylinders first, then boxes), ``-1`` where the ray reports the range
    (it hits nothing nearer) or meets the ground first: (14,) int32.

    Where two obstacles are equally near (a ray starting inside both), the lower index. The
    same casting as :func:`cast`, kept per obstacle instead of folded, so a ray's obstacle
    is at exactly its distance.
    """
    rng = jnp.asarray(params.lidar_range, jnp.float32)
    dh, dv = _cast_kernel(state.pos, state.yaw, state.obstacle_xy, state.box_base, params.cyl_radius,
                          params.cyl_height, params.box_half, rng, False, per_obstacle=True)
    per_ray = _fourteen(dh, dv)  # (14, N)
    nearest = jnp.min(per_ray, axis=1, initial=jnp.inf)
    limit = jnp.full(N_RAYS, rng)  # nothing at or beyond the range is a return
    if params.lidar_sees_ground:  # rays d_8 … d_10 point down
        limit = limit.at[7:10].set(jnp.minimum(rng, _ground(state.pos, state.yaw)))
    index = jnp.argmin(per_ray, axis=1) if per_ray.shape[1] else jnp.zeros(N_RAYS, jnp.int32)
    return jnp.where(nearest < limit, index, -1).astype(jnp.int32)


def cast(state: EnvState, params: EnvParams) -> jnp.ndarray:
    """The 14 LIDAR distances (metres) of the UAV in ``state``; d_4 and d_11 are one ray."""
    return _cast_batched[bool(params.lidar_sees_ground)](
        state.pos,
        state.yaw,
        state.obstacle_xy,
        state.box_base,
        params.cyl_radius,
        params.cyl_height,
        params.box_half,
        jnp.asarray(params.lidar_range, jnp.float32),
    )
