"""Geometry primitives against hand-computed cases and brute-force sampling."""

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavpath.world import geometry

INF = np.inf
coord = st.floats(-5.0, 5.0, allow_nan=False)
size = st.floats(0.2, 3.0)


def interval(fn, *args):
    t_in, t_out = fn(*(jnp.asarray(a, jnp.float32) for a in args))
    return float(t_in), float(t_out)


# Unit cylinder at the origin, z in [0, 2]; directions need not be unit.
CYL = ((0.0, 0.0), 1.0, 0.0, 2.0)


@pytest.mark.parametrize(
    "o, d, expected",
    [
        ((-5, 0, 1), (1, 0, 0), (4, 6)),  # along x through the axis
        ((0, -5, 1), (0, 2, 0), (2, 3)),  # along y, direction not unit
        ((0.5, 0, 5), (0, 0, -1), (3, 5)),  # vertical: enters through the top cap
        ((0, 0, -3), (0, 0, 1), (3, 5)),  # vertical from below: bottom cap
        ((-3, 0, 3), (1, 0, -1), (2, 3)),  # enters the side, leaves through the bottom
        ((0, 0, 1), (1, 0, 0), (-1, 1)),  # from inside: t_in < 0 < t_out
        ((-5, 1, 1), (1, 0, 0), (5, 5)),  # tangent to the side: one point
        ((-5, 0, 2), (1, 0, 0), (4, 6)),  # along the top cap's plane: caps are closed
    ],
)
def test_cylinder_interval_hand_cases(o, d, expected):
    assert interval(geometry.cylinder_interval, o, d, *CYL) == pytest.approx(expected, abs=1e-5)


@pytest.mark.parametrize(
    "o, d",
    [
        ((-5, 2, 1), (1, 0, 0)),  # passes beside
        ((-5, 0, 3), (1, 0, 0)),  # passes above
        ((2, 0, 5), (0, 0, -1)),  # vertical, outside the disc
        ((-5, 0, 1), (-1, 0, 0)),  # the solid is behind: interval at negative t only
        ((-5, 0, 1), (0, 0, 0)),  # no motion, outside
    ],
)
def test_cylinder_interval_misses(o, d):
    t_in, t_out = interval(geometry.cylinder_interval, o, d, *CYL)
    hit = t_in <= t_out and t_out >= 0
    assert not hit


UNIT_BOX = ((0, 0, 0), (1, 1, 1))


@pytest.mark.parametrize(
    "o, d, expected",
    [
        ((-1, 0.5, 0.5), (1, 0, 0), (1, 2)),
        ((2, 0.5, 0.5), (-2, 0, 0), (0.5, 1)),  # negative, non-unit direction
        ((0.5, 0.5, 3), (0, 0, -1), (2, 3)),  # straight down onto the top
        ((0.5, 0.5, 0.5), (1, 0, 0), (-0.5, 0.5)),  # from inside
        ((-1, 1, 0.5), (1, 0, 0), (1, 2)),  # sliding along a face: faces are closed
        ((-1, 1, 0.5), (1, -1, 0), (1, 1)),  # touching an edge: one point
        ((0.5, 0.5, 0.5), (0, 0, 0), (-INF, INF)),  # no motion, inside: all t
    ],
)
def test_box_interval_hand_cases(o, d, expected):
    assert interval(geometry.box_interval, o, d, *UNIT_BOX) == pytest.approx(expected, abs=1e-5)


@pytest.mark.parametrize(
    "o, d", [((-1, 2, 0.5), (1, 0, 0)), ((-1, 0.5, 0.5), (-1, 0, 0)), ((2, 2, 2), (0, 0, 0))]
)
def test_box_interval_misses(o, d):
    t_in, t_out = interval(geometry.box_interval, o, d, *UNIT_BOX)
    assert not (t_in <= t_out and t_out >= 0)


def test_no_nan_for_zero_direction_components():
    # Every combination of zero / non-zero (including -0.0) components, from inside and outside.
    comps = [0.0, -0.0, 1.0, -0.7]
    d = jnp.asarray([[a, b, c] for a in comps for b in comps for c in comps], jnp.float32)
    for o in ([0.5, 0.5, 0.5], [3.0, -2.0, 0.5], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]):
        o = jnp.broadcast_to(jnp.asarray(o, jnp.float32), d.shape)
        box = geometry.box_interval(o, d, jnp.zeros(3), jnp.ones(3))
        cyl = geometry.cylinder_interval(o, d, jnp.zeros(2), 1.0, 0.0, 1.0)
        outs = [*box, *cyl, geometry.segment_entry(*box)]
        outs.append(geometry.sphere_entry(o, o + d, jnp.zeros(3), 1.0))
        assert not any(np.isnan(np.asarray(x)).any() for x in outs)


@pytest.mark.parametrize(
    "t_in, t_out, expected",
    [
        (0.5, 2.0, 0.5),
        (-1.0, 0.3, 0.0),  # starts inside
        (1.0, 1.0, 1.0),  # touches at the very end
        (1.5, 2.0, INF),  # beyond the end
        (-2.0, -1.0, INF),  # behind the start
        (0.7, 0.2, INF),  # empty interval
        (-INF, INF, 0.0),  # always inside
    ],
)
def test_segment_entry(t_in, t_out, expected):
    assert float(geometry.segment_entry(jnp.float32(t_in), jnp.float32(t_out))) == expected


@settings(max_examples=150, deadline=None)
@given(
    p0=st.tuples(coord, coord, coord),
    p1=st.tuples(coord, coord, coord),
    center=st.tuples(coord, coord, coord),
    radius=size,
)
def test_sphere_entry_matches_sampling(p0, p1, center, radius):
    p0, p1, center = np.array(p0), np.array(p1), np.array(center)
    t = np.linspace(0.0, 1.0, 20001)
    dist = np.linalg.norm(p0 + t[:, None] * (p1 - p0) - center, axis=1)
    # Skip segments that only graze the sphere, where sampling and the root legitimately differ.
    if abs(dist.min() - radius) < 1e-2:
        return
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    got = float(geometry.sphere_entry(f(p0), f(p1), f(center), f(radius)))
    inside = dist <= radius
    if not inside.any():
        assert got == INF
    else:
        step = np.linalg.norm(p1 - p0) / 20000
        tol = max(1e-4, 2 * step / max(np.linalg.norm(p1 - p0), 1e-9))
        assert got == pytest.approx(t[np.argmax(inside)], abs=tol)


def test_sphere_entry_degenerate_segments():
    c = jnp.zeros(3)
    inside, outside = jnp.array([0.1, 0.0, 0.0]), jnp.array([3.0, 0.0, 0.0])
    assert float(geometry.sphere_entry(inside, inside, c, 1.0)) == 0.0
    assert float(geometry.sphere_entry(outside, outside, c, 1.0)) == INF


# ---------------------------------------------------------------------------------------
# Footprints and point distances against sampled shapes
# ---------------------------------------------------------------------------------------
def rounded_rect_outline(center, half, radius, spacing=0.04):
    """Points on the boundary of {p : dist(p, center ± half) <= radius}: four offset edges
    and four corner arcs."""
    pts = []
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        corner = center + np.array([sx, sy]) * half
        theta = np.linspace(0, np.pi / 2, max(2, int(radius * np.pi / 2 / spacing)))
        pts.append(corner + radius * np.stack([sx * np.cos(theta), sy * np.sin(theta)], 1))
    for axis in (0, 1):
        n = max(2, int(2 * half[1 - axis] / spacing))
        s = np.linspace(-half[1 - axis], half[1 - axis], n)
        for sign in (-1, 1):
            edge = np.zeros((n, 2))
            edge[:, axis] = sign * (half[axis] + radius)
            edge[:, 1 - axis] = s
            pts.append(center + edge)
    return np.concatenate(pts)


def depth_in(p, center, half, radius):
    """How deep points lie inside the shape (negative outside): its radius minus the signed
    distance to the core rectangle."""
    q = np.abs(p - center) - half
    to_core = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)
    return radius - to_core


def footprint(draw):
    center = np.array([draw(coord), draw(coord)])
    kind = draw(st.sampled_from(["circle", "rect", "rounded"]))
    half = np.zeros(2) if kind == "circle" else np.array([draw(size), draw(size)])
    radius = 0.0 if kind == "rect" else draw(size)
    return center, half, radius


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_footprint_gap_matches_sampling(data):
    a, b = footprint(data.draw), footprint(data.draw)
    got = float(geometry.footprint_gap(*(jnp.asarray(x, jnp.float32) for x in (*a, *b))))
    out_a, out_b = rounded_rect_outline(*a), rounded_rect_outline(*b)
    sampled = np.min(np.linalg.norm(out_a[:, None] - out_b[None], axis=-1))
    # Overlap, containment included: part of one outline lies inside the other shape.
    depth = max(depth_in(out_a, *b).max(), depth_in(out_b, *a).max())
    if depth > 0.02:
        assert got < 0
    elif depth < 0 and sampled > 0.05:  # clearly apart (touching pairs are not judged)
        assert got == pytest.approx(sampled, abs=0.03)  # outline spacing 0.04 m


@pytest.mark.parametrize(
    "a, b, expected",
    [
        (((0, 0), (1, 1), 0), ((1.7, 0), (1, 1), 0), -0.3),  # squares overlapping by 0.3 in x
        (((0, 0), (1, 1), 0), ((0, 0.5), (1, 1), 0), -1.5),  # shortest way out is along y
        (((0, 0), (0, 0), 1), ((3, 4), (0, 0), 2), 2.0),  # circles 5 apart
        (((0, 0), (0, 0), 1), ((0.5, 0), (2, 2), 0), -2.5),  # circle centre inside a square
        (((0, 0), (1, 1), 0), ((4, 5), (0, 0), 1), 4.0),  # circle beyond a corner: 3-4-5
    ],
)
def test_footprint_gap_hand_cases(a, b, expected):
    got = geometry.footprint_gap(*(jnp.asarray(x, jnp.float32) for x in (*a, *b)))
    assert float(got) == pytest.approx(expected, abs=1e-5)


def box_surface(lo, hi, n=61):
    """Grid points on the six faces of the box [lo, hi]."""
    u = np.linspace(0, 1, n)
    g = np.stack(np.meshgrid(u, u), -1).reshape(-1, 2)
    pts = []
    for axis in range(3):
        others = [i for i in range(3) if i != axis]
        for side in (lo[axis], hi[axis]):
            p = np.empty((len(g), 3))
            p[:, axis] = side
            p[:, others] = lo[others] + g * (hi[others] - lo[others])
            pts.append(p)
    return np.concatenate(pts)


def cylinder_surface(center, radius, z_lo, z_hi, n=201):
    theta = np.linspace(0, 2 * np.pi, n)
    z = np.linspace(z_lo, z_hi, n)
    rr = np.linspace(0, radius, n // 2)
    side = np.stack(np.meshgrid(theta, z), -1).reshape(-1, 2)
    side = np.column_stack([radius * np.cos(side[:, 0]), radius * np.sin(side[:, 0]), side[:, 1]])
    disc = np.stack(np.meshgrid(theta, rr), -1).reshape(-1, 2)
    disc = np.column_stack([disc[:, 1] * np.cos(disc[:, 0]), disc[:, 1] * np.sin(disc[:, 0])])
    caps = [np.column_stack([disc, np.full(len(disc), zc)]) for zc in (z_lo, z_hi)]
    return np.concatenate([side, *caps]) + np.array([*center, 0.0])


@settings(max_examples=100, deadline=None)
@given(
    p=st.tuples(coord, coord, coord),
    lo=st.tuples(coord, coord, coord),
    ext=st.tuples(size, size, size),
)
def test_point_box_distance_matches_sampling(p, lo, ext):
    p, lo = np.array(p), np.array(lo)
    hi = lo + np.array(ext)
    inside = np.all((p >= lo) & (p <= hi))
    expected = 0.0 if inside else np.linalg.norm(box_surface(lo, hi) - p, axis=1).min()
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    got = float(geometry.point_box_distance(f(p), f(lo), f(hi)))
    assert got == pytest.approx(expected, abs=0.05)  # grid spacing <= 3/60 m


@settings(max_examples=100, deadline=None)
@given(p=st.tuples(coord, coord, coord), c=st.tuples(coord, coord), radius=size, z=coord, h=size)
def test_point_cylinder_distance_matches_sampling(p, c, radius, z, h):
    p, c = np.array(p), np.array(c)
    inside = np.linalg.norm(p[:2] - c) <= radius and z <= p[2] <= z + h
    surface = cylinder_surface(c, radius, z, z + h)
    expected = 0.0 if inside else np.linalg.norm(surface - p, axis=1).min()
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    got = float(geometry.point_cylinder_distance(f(p), f(c), f(radius), f(z), f(z + h)))
    assert got == pytest.approx(expected, abs=0.06)  # arc spacing <= 3·2π/200 ≈ 0.094 m


def test_box_bounds():
    lo, hi = geometry.box_bounds(jnp.array([[10.0, 20.0]]), jnp.array([[1.0, 2.0, 3.0]]), jnp.array([5.0]))
    np.testing.assert_allclose(lo, [[9, 18, 5]])
    np.testing.assert_allclose(hi, [[11, 22, 11]])
