"""Exact line–solid intersection intervals for vertical cylinders and axis-aligned boxes.

Every obstacle of the world is a convex solid, so a line ``p(t) = o + t·d`` meets it on a
single interval ``[t_in, t_out]`` (empty when ``t_in > t_out``). The swept collision test
(:mod:`uavpath.world.env`) checks the segment ``t ∈ [0, 1]`` with ``d = p1 − p0``: it hits when the
interval meets ``[0, 1]``. The LIDAR (:mod:`uavpath.world.lidar`) uses the same intervals, written
out so that its 14 rays share most of the work.

All functions broadcast over leading axes (rays × obstacles, environments, ...), take and
return float32 arrays, and never produce NaN: a zero direction component is handled
through :func:`reciprocal` rather than ``1/0``. The pieces (:func:`slab`,
:func:`disc_interval`) take what depends on the direction alone precomputed, so a batch of
segments tested against many obstacles pays for it once per segment.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jnp.ndarray

_INF = jnp.inf
_PARALLEL = 1e30  # reciprocal of a zero direction component: finite, and flags the line


def reciprocal(d: Array) -> Array:
    """``1 / d`` elementwise for :func:`slab`, shareable by every solid a line is tested
    against; an exactly zero component (either sign) gives ``1e30``."""
    return 1.0 / jnp.where(d == 0, 1.0 / _PARALLEL, d)


def slab(o: Array, inv_d: Array, lo: Array, hi: Array) -> tuple[Array, Array]:
    """Interval of ``t`` with ``lo <= o + t·d <= hi`` along one axis, from ``inv_d =
    reciprocal(d)`` (elementwise, broadcasting). A line parallel to the slab is inside it
    for all ``t`` or for none (its faces are closed)."""
    t1, t2 = (lo - o) * inv_d, (hi - o) * inv_d
    parallel = jnp.abs(inv_d) >= _PARALLEL
    inside = (o >= lo) & (o <= hi)
    t_in = jnp.where(parallel, jnp.where(inside, -_INF, _INF), jnp.minimum(t1, t2))
    t_out = jnp.where(parallel, jnp.where(inside, _INF, -_INF), jnp.maximum(t1, t2))
    return t_in, t_out


def disc_terms(dx: Array, dy: Array) -> tuple[Array, Array, Array]:
    """What :func:`disc_interval` needs of a direction, shareable by many discs:
    ``(a = dx² + dy², 1/a (1 where a = 0), a == 0)``."""
    a = dx * dx + dy * dy
    level = a == 0
    return a, 1.0 / jnp.where(level, 1.0, a), level


def disc_interval(rx, ry, dx, dy, radius, terms) -> tuple[Array, Array]:
    """Interval of ``t`` with ``|r + t·d|_xy <= radius``, for the offset ``r = o − centre``.

    The condition is a quadratic in ``t``; a direction with no horizontal component is
    inside for all ``t`` or for none. ``terms = disc_terms(dx, dy)``. Empty as ``(inf, −inf)``.
    """
    a, inv_a, vertical = terms
    half_b = rx * dx + ry * dy
    c = rx * rx + ry * ry - radius * radius
    disc = half_b * half_b - a * c
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    inside = c <= 0
    t_in = jnp.where(vertical, jnp.where(inside, -_INF, _INF), (-half_b - root) * inv_a)
    t_out = jnp.where(vertical, jnp.where(inside, _INF, -_INF), (-half_b + root) * inv_a)
    miss = ~vertical & (disc < 0)
    return jnp.where(miss, _INF, t_in), jnp.where(miss, -_INF, t_out)


def box_interval(o: Array, d: Array, lo: Array, hi: Array) -> tuple[Array, Array]:
    """Slab-method interval of the line ``o + t·d`` inside the box ``[lo, hi]``.

    Args:
      o, d: ``(..., 3)`` line origin and direction (``d`` need not be unit).
      lo, hi: ``(..., 3)`` box corners, broadcastable against ``o``.

    Returns:
      ``(t_in, t_out)``, each of shape ``(...)``; empty when ``t_in > t_out``.
    """
    t = [slab(o[..., i], reciprocal(d[..., i]), lo[..., i], hi[..., i]) for i in range(3)]
    return (
        jnp.maximum(jnp.maximum(t[0][0], t[1][0]), t[2][0]),
        jnp.minimum(jnp.minimum(t[0][1], t[1][1]), t[2][1]),
    )


def cylinder_interval(
    o: Array, d: Array, center_xy: Array, radius: Array, z_lo: Array, z_hi: Array
) -> tuple[Array, Array]:
    """Interval of the line ``o + t·d`` inside a vertical solid cylinder, caps included.

    The cylinder is ``{|p_xy − center_xy| <= radius, z_lo <= p_z <= z_hi}``: the intersection
    of :func:`disc_interval` and the z :func:`slab`.

    Args:
      o, d: ``(..., 3)`` line origin and direction.
      center_xy: ``(..., 2)``; radius, z_lo, z_hi: ``(...)``, all broadcastable.

    Returns:
      ``(t_in, t_out)`` of shape ``(...)``.
    """
    dx, dy = d[..., 0], d[..., 1]
    r_in, r_out = disc_interval(
        o[..., 0] - center_xy[..., 0], o[..., 1] - center_xy[..., 1], dx, dy, radius, disc_terms(dx, dy)
    )
    z_in, z_out = slab(o[..., 2], reciprocal(d[..., 2]), z_lo, z_hi)
    return jnp.maximum(r_in, z_in), jnp.minimum(r_out, z_out)


def segment_entry(t_in: Array, t_out: Array) -> Array:
    """Fraction ``t ∈ [0, 1]`` at which a segment enters the solid, or ``inf`` if it never does."""
    hit = (t_in <= t_out) & (t_in <= 1.0) & (t_out >= 0.0)
    return jnp.where(hit, jnp.maximum(t_in, 0.0), _INF)


def sphere_entry(p0: Array, p1: Array, center: Array, radius: Array) -> Array:
    """Fraction ``t ∈ [0, 1]`` at which the segment ``p0 → p1`` enters a ball, else ``inf``."""
    d = [p1[..., i] - p0[..., i] for i in range(3)]
    rel = [p0[..., i] - center[..., i] for i in range(3)]
    a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    half_b = rel[0] * d[0] + rel[1] * d[1] + rel[2] * d[2]
    c = rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2] - radius * radius
    disc = half_b * half_b - a * c
    safe_a = jnp.where(a == 0, 1.0, a)
    t = (-half_b - jnp.sqrt(jnp.maximum(disc, 0.0))) / safe_a
    inside_now = c <= 0
    crosses = (a > 0) & (disc >= 0) & (t >= 0) & (t <= 1)
    return jnp.where(inside_now, 0.0, jnp.where(crosses, t, _INF))


def footprint_gap(
    center_a: Array, half_a: Array, radius_a: Array, center_b: Array, half_b: Array, radius_b: Array | float
) -> Array:
    """Horizontal clearance between two rounded rectangles (negative when they overlap).

    A footprint is the set of points within ``radius`` of the rectangle ``center ± half``: a
    circle has ``half = 0``, an axis-aligned rectangle has ``radius = 0``. The clearance is the
    distance between the core rectangles minus both radii, which is exact for circle–circle,
    circle–rectangle and rectangle–rectangle pairs.
    """
    ex = jnp.abs(center_a[..., 0] - center_b[..., 0]) - (half_a[..., 0] + half_b[..., 0])
    ey = jnp.abs(center_a[..., 1] - center_b[..., 1]) - (half_a[..., 1] + half_b[..., 1])
    sx, sy = jnp.maximum(ex, 0.0), jnp.maximum(ey, 0.0)
    # Overlapping cores: minus the smallest penetration depth, so the sign stays meaningful.
    core = jnp.where((ex < 0) & (ey < 0), jnp.maximum(ex, ey), jnp.sqrt(sx * sx + sy * sy))
    return core - radius_a - radius_b


def point_box_distance(p: Array, lo: Array, hi: Array) -> Array:
    """Euclidean distance from ``p`` to the box ``[lo, hi]`` (0 inside)."""
    gap = [jnp.maximum(jnp.maximum(lo[..., i] - p[..., i], p[..., i] - hi[..., i]), 0.0) for i in range(3)]
    return jnp.sqrt(gap[0] * gap[0] + gap[1] * gap[1] + gap[2] * gap[2])


def point_cylinder_distance(
    p: Array, center_xy: Array, radius: Array, z_lo: Array | float, z_hi: Array
) -> Array:
    """Euclidean distance from ``p`` to a vertical solid cylinder (0 inside)."""
    rx, ry = p[..., 0] - center_xy[..., 0], p[..., 1] - center_xy[..., 1]
    radial = jnp.maximum(jnp.sqrt(rx * rx + ry * ry) - radius, 0.0)
    vertical = jnp.maximum(jnp.maximum(z_lo - p[..., 2], p[..., 2] - z_hi), 0.0)
    return jnp.sqrt(radial * radial + vertical * vertical)


def box_bounds(center_xy: Array, half: Array, base: Array) -> tuple[Array, Array]:
    """Corners ``(lo, hi)`` (N, 3) of boxes with horizontal centres (N, 2), half extents
    (N, 3) and bottom heights (N,)."""
    lo = jnp.concatenate([center_xy - half[..., :2], base[..., None]], axis=-1)
    hi = jnp.concatenate([center_xy + half[..., :2], (base + 2 * half[..., 2])[..., None]], axis=-1)
    return lo, hi


def batch_last(kernel):
    """Run ``kernel`` per environment, but with the batch axis *last* under ``jax.vmap``.

    ``kernel(*args, batched=False)`` must be written to broadcast over trailing batch dimensions: every
    argument and every output has its per-environment shape followed by the same number of
    trailing batch axes (``0`` for one environment; size 1 for an argument that is not
    batched). Called directly it is the per-environment function (no batch axes). Under
    ``vmap`` the batch axis that vmap would put in front is moved to the end instead, so the
    elementwise loops XLA fuses run contiguously over environments (about 2x faster on CPU
    than batch-first broadcasting over small ray × obstacle axes). The results are the same
    arrays either way: it is the same code, only the memory layout differs (and
    ``batched=True``, which the kernel may use to choose e.g. loop unrolling).
    """
    from jax.custom_batching import custom_vmap  # noqa: PLC0415

    f = custom_vmap(lambda *args: kernel(*args))  # called directly: batched=False

    @f.def_vmap
    def _rule(axis_size, in_batched, *args):
        moved = [
            jnp.moveaxis(a, 0, -1) if b else jnp.asarray(a)[..., None]
            for a, b in zip(args, in_batched, strict=True)
        ]
        out = kernel(*moved, batched=True)

        def back(x):
            x = jnp.broadcast_to(x, x.shape[:-1] + (axis_size,))
            return jnp.moveaxis(x, -1, 0)

        out = jax.tree.map(back, out)
        return out, jax.tree.map(lambda _: True, out)

    return f
