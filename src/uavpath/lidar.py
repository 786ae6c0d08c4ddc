"""The 14-ray LIDAR of section IV-A: exact analytic ray casting against every obstacle.

Seven rays fan out in the horizontal plane over [−90°, 90°] around the heading (``d_1`` …
``d_7``, right to left) and seven in the heading's vertical plane over [−90°, 90°] of
elevation (``d_8`` … ``d_14``, down to up), 30° apart. The forward ray is shared:
``d_4 = d_11`` (Fig. 3–4). A ray that meets nothing within ``lidar_range`` reports the range.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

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


def cast(state: EnvState, params: EnvParams) -> jnp.ndarray:
    """The 14 LIDAR distances (metres) of the UAV in ``state``; d_4 and d_11 are one ray."""
    dirs = directions(state.yaw)
    unique = jnp.concatenate([dirs[:10], dirs[11:]])  # drop the duplicate forward ray d_11
    nc = params.n_cylinders
    xy = state.obstacle_xy
    box_lo, box_hi = geometry.box_bounds(xy[nc:], params.box_half, state.box_base)
    dist = cast_rays(
        state.pos, unique, xy[:nc], params.cyl_radius, params.cyl_height, box_lo, box_hi,
        params.lidar_range, params.lidar_sees_ground,
    )
    return jnp.concatenate([dist[:10], dist[3:4], dist[10:]])
