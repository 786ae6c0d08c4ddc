"""The 14-ray LIDAR of section IV-A: exact analytic ray casting against every obstacle.

Seven rays fan out in the horizontal plane over [−90°, 90°] around the heading (``d_1`` …
``d_7``, right to left) and seven in the heading's vertical plane over [−90°, 90°] of
elevation (``d_8`` … ``d_14``, down to up), 30° apart. The forward ray is shared:
``d_4 = d_11`` (Fig. 3–4). A ray that meets nothing within ``lidar_range`` reports the range.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from uavpath import geometry

if TYPE_CHECKING:  # pragma: no cover
    from uavpath.env import EnvParams, EnvState

N_RAYS = 14
ANGLES = jnp.deg2rad(jnp.arange(-90.0, 91.0, 30.0))  # (7,)


def directions(yaw: jnp.ndarray) -> jnp.ndarray:
    """Unit directions of the 14 rays for a UAV heading ``yaw``: (14, 3)."""
    azimuth = yaw + ANGLES
    horizontal = jnp.stack([jnp.cos(azimuth), jnp.sin(azimuth), jnp.zeros(7)], axis=-1)
    fwd = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    vertical = jnp.concatenate(
        [jnp.cos(ANGLES)[:, None] * fwd[None], jnp.sin(ANGLES)[:, None]], axis=-1
    )
    return jnp.concatenate([horizontal, vertical])


def cast_rays(
    origin: jnp.ndarray,
    dirs: jnp.ndarray,
    cyl_xy: jnp.ndarray,
    cyl_radius: jnp.ndarray,
    cyl_height: jnp.ndarray,
    box_lo: jnp.ndarray,
    box_hi: jnp.ndarray,
    max_range: float,
    sees_ground: bool = True,
) -> jnp.ndarray:
    """Distance along each unit ray in ``dirs`` (R, 3) from ``origin`` (3,) to the first hit.

    Cylinders stand on the ground (``z ∈ [0, height]``); boxes are ``[box_lo, box_hi]``; the
    ground plane ``z = 0`` counts as a surface when ``sees_ground``. Returns (R,) distances,
    ``max_range`` where nothing is within range.
    """
    o = origin[None, None, :]
    d = dirs[:, None, :]
    c_in, c_out = geometry.cylinder_interval(o, d, cyl_xy[None], cyl_radius[None], 0.0, cyl_height[None])
    b_in, b_out = geometry.box_interval(o, d, box_lo[None], box_hi[None])
    # Separate minima (no concatenation) keep each obstacle kind in one fused loop.
    dist = jnp.minimum(
        jnp.min(geometry.ray_distance(c_in, c_out, max_range), axis=1, initial=max_range),
        jnp.min(geometry.ray_distance(b_in, b_out, max_range), axis=1, initial=max_range),
    )
    if sees_ground:
        down = dirs[:, 2] < 0
        t_ground = jnp.where(down, origin[2] / jnp.where(down, -dirs[:, 2], 1.0), max_range)
        dist = jnp.minimum(dist, jnp.clip(t_ground, 0.0, max_range))
    return dist


_V_UNIQUE = (0, 1, 2, 4, 5, 6)  # vertical-plane rays other than the shared forward one


def _cast_kernel(pos, yaw, xy, box_base, cyl_radius, cyl_height, box_half, max_range, batched):
    """The 13 distinct distances, written to broadcast over trailing batch axes (see
    :func:`uavpath.geometry.batch_last`): ``pos (3, *B)``, ``yaw (*B)``, ``xy (N, 2, *B)``,
    ``box_base (Nb, *B)``, ``cyl_radius, cyl_height (Nc, *B)``, ``box_half (Nb, 3, *B)``,
    ``max_range (*B)`` → ``(h (7, *B), v (6, *B))`` (ground not included).

    Component-wise (no length-3 axes), split into the 7 horizontal rays, whose zero vertical
    component skips the z slab, and the 6 other vertical-plane rays, with a running minimum
    over obstacles. For a batch the obstacles are a ``lax.scan`` (its body is one fused loop
    over rays × environments; broadcasting over an obstacle axis instead made XLA:CPU
    recompute the ray directions' cos/sin per ray–obstacle pair, and unrolled straight-line
    code got fused into, and recomputed by, every consumer); for one environment the
    obstacles are an axis (rays × obstacles, then a min: few fusions, little dispatch).
    The values are exactly those of :func:`cast_rays` on :func:`directions`.
    """
    nb = yaw.ndim
    nc = cyl_radius.shape[0]
    one = (1,) * nb
    o = tuple(pos[i][None] for i in range(3))
    azimuth = yaw[None] + ANGLES.reshape((7,) + one)
    c_yaw, s_yaw = jnp.cos(yaw)[None], jnp.sin(yaw)[None]
    va = ANGLES[jnp.array(_V_UNIQUE)].reshape((6,) + one)
    dirs = (
        (jnp.cos(azimuth), jnp.sin(azimuth), None),
        (jnp.cos(va) * c_yaw, jnp.cos(va) * s_yaw, jnp.broadcast_to(jnp.sin(va), (6,) + one)),
    )
    rng = max_range[None]

    # One environment: the obstacles become an axis. A batch: a scan over obstacles.
    ex = (lambda v: v[:, None]) if not batched else (lambda v: v)  # noqa: E731
    o_, dirs_ = tuple(ex(v) for v in o), tuple(tuple(None if v is None else ex(v) for v in d) for d in dirs)
    rng_ = ex(rng)
    if batched:
        fold = jnp.minimum
    else:
        fold = lambda b, t: jnp.minimum(b, jnp.min(t, axis=1, initial=jnp.inf))  # noqa: E731

    def cyl(best, ob):
        cx, cy, r, h = (v[None] for v in ob)
        out = []
        for b, d in zip(best, dirs_, strict=True):
            t_in, t_out = geometry.cylinder_interval_xyz(o_, d, (cx, cy), r, 0.0, h)
            out.append(fold(b, geometry.ray_distance(t_in, t_out, rng_)))
        return tuple(out), None

    def box(best, ob):
        bx, by, base, hx, hy, hz = ob
        lo = (bx - hx, by - hy, base)
        hi = (bx + hx, by + hy, base + 2 * hz)
        lo, hi = [v[None] for v in lo], [v[None] for v in hi]
        out = []
        for b, d in zip(best, dirs_, strict=True):
            t_in, t_out = geometry.box_interval_xyz(o_, d, lo, hi)
            out.append(fold(b, geometry.ray_distance(t_in, t_out, rng_)))
        return tuple(out), None

    best = tuple(jnp.broadcast_to(rng, d[0].shape) for d in dirs)  # nothing within range
    cyl_args = (xy[:nc, 0], xy[:nc, 1], cyl_radius, cyl_height)
    box_args = (xy[nc:, 0], xy[nc:, 1], box_base, box_half[:, 0], box_half[:, 1], box_half[:, 2])
    if batched:
        best, _ = jax.lax.scan(cyl, best, cyl_args)
        best, _ = jax.lax.scan(box, best, box_args)
    else:
        best, _ = cyl(best, cyl_args)
        best, _ = box(best, box_args)
    return best


def _cast_full(
    pos, yaw, xy, box_base, cyl_radius, cyl_height, box_half, max_range, sees_ground, batched=False
):
    dh, dv = _cast_kernel(pos, yaw, xy, box_base, cyl_radius, cyl_height, box_half, max_range, batched)
    if sees_ground:
        dz = jnp.broadcast_to(jnp.sin(ANGLES[jnp.array(_V_UNIQUE)]).reshape((6,) + (1,) * yaw.ndim), dv.shape)
        down = dz < 0
        t_ground = jnp.where(down, pos[2][None] / jnp.where(down, -dz, 1.0), max_range[None])
        dv = jnp.minimum(dv, jnp.clip(t_ground, 0.0, max_range[None]))
    return jnp.concatenate([dh, dv[:3], dh[3:4], dv[3:]])


_cast_batched = {
    g: geometry.batch_last(lambda *a, g=g, **kw: _cast_full(*a, sees_ground=g, **kw)) for g in (False, True)
}


def cast(state: EnvState, params: EnvParams) -> jnp.ndarray:
    """The 14 LIDAR distances (metres) of the UAV in ``state``; d_4 and d_11 are one ray."""
    return _cast_batched[bool(params.lidar_sees_ground)](
        state.pos, state.yaw, state.obstacle_xy, state.box_base, params.cyl_radius,
        params.cyl_height, params.box_half, jnp.asarray(params.lidar_range, jnp.float32),
    )
