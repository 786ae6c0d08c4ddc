"""The 14-ray LIDAR against an independent ray march and hand-built scenes."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from uavpath.world import env, lidar

RANGE = 50.0
STEP = 0.01  # march resolution (m)
N_CYL, N_BOX = 4, 3  # fixed shapes so the cast compiles once; unused obstacles are parked
FAR = -1.0e4


def make_world(cyl, boxes, pos, yaw, sees_ground=True):
    """(state, params) with the given cylinders (x, y, r, h) and boxes (lo (3,), hi (3,))."""
    cyl = list(cyl) + [(FAR, FAR, 1.0, 1.0)] * (N_CYL - len(cyl))
    boxes = list(boxes) + [((FAR, FAR, 0.0), (FAR + 1, FAR + 1, 1.0))] * (N_BOX - len(boxes))
    lo, hi = np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    params = dataclasses.replace(
        env.make_params("E0", lidar_range=RANGE, lidar_sees_ground=sees_ground),
        cyl_radius=f32([c[2] for c in cyl]),
        cyl_height=f32([c[3] for c in cyl]),
        box_half=f32((hi - lo) / 2),
    )
    xy = np.concatenate([[c[:2] for c in cyl], (lo[:, :2] + hi[:, :2]) / 2])
    state = dataclasses.replace(
        EMPTY, pos=f32(pos), yaw=f32(yaw), obstacle_xy=f32(xy), box_base=f32(lo[:, 2])
    )
    return state, params


EMPTY = env.reset(jax.random.PRNGKey(0), env.make_params("E0"))[1]  # a state to edit
cast = jax.jit(lidar.cast)


def ray_directions(yaw):
    """The 14 rays as the spec states them, written out independently of the implementation."""
    k = np.deg2rad(np.arange(-90, 91, 30))
    fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    horizontal = np.stack([np.cos(yaw + k), np.sin(yaw + k), 0 * k], 1)  # d_1 right … d_7 left
    vertical = np.cos(k)[:, None] * fwd + np.sin(k)[:, None] * np.array([0, 0, 1])  # d_8 down …
    return np.concatenate([horizontal, vertical])


def march(pos, dirs, cyl, boxes, sees_ground, grow=0.0):
    """First sample distance (multiple of STEP) at which each ray is inside a solid grown by
    ``grow`` (negative shrinks); RANGE when no sample within range is."""
    t = np.arange(0.0, RANGE + STEP / 2, STEP)
    p = pos + t[None, :, None] * dirs[:, None, :]  # (rays, samples, 3)
    inside = np.zeros(p.shape[:2], bool)
    for x, y, r, h in cyl:
        radial = np.hypot(p[..., 0] - x, p[..., 1] - y) <= r + grow
        inside |= radial & (p[..., 2] >= -grow) & (p[..., 2] <= h + grow)
    for lo, hi in boxes:
        inside |= np.all((p >= np.array(lo) - grow) & (p <= np.array(hi) + grow), axis=-1)
    if sees_ground:
        inside |= p[..., 2] <= grow
    return np.where(inside.any(1), t[np.argmax(inside, 1)], RANGE)


# Worlds: obstacles within reach of a UAV near the origin, sometimes hugging a surface.
pos_xy = st.floats(-40.0, 40.0)
cylinders = st.tuples(pos_xy, pos_xy, st.floats(0.5, 15.0), st.floats(2.0, 100.0))


@st.composite
def boxes(draw):
    c = np.array([draw(pos_xy), draw(pos_xy), draw(st.floats(0.0, 80.0))])
    half = np.array([draw(st.floats(0.1, 20.0)) for _ in range(3)])
    return tuple(c - half), tuple(c + half)


@st.composite
def worlds(draw):
    cyl = draw(st.lists(cylinders, max_size=N_CYL))
    box = draw(st.lists(boxes(), max_size=N_BOX))
    yaw = draw(st.floats(-np.pi, np.pi))
    pos = np.array([draw(pos_xy), draw(pos_xy), draw(st.floats(0.05, 90.0))])
    gap = draw(st.floats(0.05, 2.0))  # how close to hug the chosen surface
    anchor = draw(st.sampled_from(["free", "cylinder side", "cylinder top", "box face"]))
    if anchor.startswith("cylinder") and cyl:
        x, y, r, h = cyl[0]
        phi = draw(st.floats(-np.pi, np.pi))
        if anchor == "cylinder side":
            pos = np.array([x + (r + gap) * np.cos(phi), y + (r + gap) * np.sin(phi), h / 2])
        else:
            pos = np.array([x + 0.9 * r * np.cos(phi), y + 0.9 * r * np.sin(phi), h + gap])
    elif anchor == "box face" and box:
        lo, hi = map(np.array, box[0])
        axis, side = draw(st.integers(0, 2)), draw(st.sampled_from([-1, 1]))
        pos = (lo + hi) / 2
        pos[axis] = (hi if side > 0 else lo)[axis] + side * gap
    pos[2] = max(pos[2], 0.05)  # the UAV is never underground (boxes may reach below z = 0)
    sees_ground = draw(st.booleans())
    return cyl, box, pos, yaw, sees_ground


@settings(max_examples=120, deadline=None)
@given(worlds())
def test_lidar_matches_ray_march(world):
    cyl, box, pos, yaw, sees_ground = world
    state, params = make_world(cyl, box, pos, yaw, sees_ground)
    got = np.asarray(cast(state, params))
    assert got[3] == got[10]  # d_4 and d_11 are one ray
    assert_matches_march(got, pos, ray_directions(yaw), cyl, box, sees_ground)


def assert_matches_march(got, pos, dirs, cyl, box, sees_ground):
    """``got`` (one distance per ray of ``dirs``) agrees with the march on every robust ray.

    A ray that grazes an edge or tangent surface, or ends near the range, has an answer that
    moves by far more than the geometry does: there a 1 cm march and the exact cast may
    legitimately disagree. Such rays are recognised by marching against solids grown and
    shrunk by 5 mm and are not compared; every other ray must agree. A world with more than
    half its rays ill-conditioned (a UAV exactly on a face) is rejected; should that happen
    often, hypothesis fails the test through its filter health check.
    """
    marched = march(pos, dirs, cyl, box, sees_ground)
    grown = march(pos, dirs, cyl, box, sees_ground, grow=0.005)
    shrunk = march(pos, dirs, cyl, box, sees_ground, grow=-0.005)
    robust = (np.abs(grown - shrunk) <= 0.05) & ((grown < RANGE) == (shrunk < RANGE))
    assume(robust.sum() >= (len(dirs) + 1) // 2)
    np.testing.assert_allclose(got[robust], marched[robust], atol=0.1)
    np.testing.assert_array_equal((got < RANGE)[robust], (marched < RANGE)[robust])


def test_ray_order_on_a_hand_built_scene():
    # Facing +x from (200, 200, 30): pillars (r = 1) 10 m to the right, 20 m to the left and
    # 30 m ahead; a small box 15 m overhead; the ground 30 m below.
    pos = np.array([200.0, 200.0, 30.0])
    cyl = [(200, 190, 1, 100), (200, 220, 1, 100), (230, 200, 1, 100)]
    box = [((197, 197, 45), (203, 203, 60))]
    got = np.asarray(cast(*make_world(cyl, box, pos, 0.0)))
    oblique = 29 / np.cos(np.pi / 6)  # ±30° elevation rays meet the pillar ahead
    expected = [9, 50, 50, 29, 50, 50, 19, 30, 30 / np.sin(np.pi / 3), oblique, 29, oblique, 50, 15]
    np.testing.assert_allclose(got, expected, atol=1e-3)


@pytest.mark.parametrize("yaw", [0.7, -2.5])
def test_ray_order_rotates_with_the_heading(yaw):
    # The same scene turned with the UAV: pillars are round, so only their centres move.
    pos = np.array([200.0, 200.0, 30.0])
    fwd, right = np.array([np.cos(yaw), np.sin(yaw)]), np.array([np.sin(yaw), -np.cos(yaw)])
    centres = [pos[:2] + 10 * right, pos[:2] - 20 * right, pos[:2] + 30 * fwd]
    cyl = [(*c, 1, 100) for c in centres]
    got = np.asarray(cast(*make_world(cyl, [], pos, yaw)))
    np.testing.assert_allclose(got[[0, 3, 6, 10]], [9, 29, 19, 29], atol=1e-3)


def test_downward_ray_hits_a_cylinder_cap():
    # 30 m above a 50 m pillar: d_8 reports z − height, not the ground at 80 m.
    got = np.asarray(cast(*make_world([(0, 0, 5, 50)], [], [1.0, -2.0, 80.0], 1.0)))
    assert got[7] == pytest.approx(30.0, abs=1e-4)
    assert got[13] == RANGE


def test_vertical_rays_hit_box_top_and_bottom():
    box = [((-10, -10, 60), (10, 10, 80))]
    below = np.asarray(cast(*make_world([], box, [2.0, 3.0, 40.0], 0.3)))
    above = np.asarray(cast(*make_world([], box, [2.0, 3.0, 95.0], 0.3)))
    assert below[13] == pytest.approx(20.0, abs=1e-4)  # up to the bottom face
    assert below[7] == pytest.approx(40.0, abs=1e-4)  # down to the ground
    assert above[7] == pytest.approx(15.0, abs=1e-4)  # down to the top face
    assert above[13] == RANGE


@pytest.mark.parametrize("sees_ground", [True, False])
def test_ground_seen_only_by_downward_rays(sees_ground):
    got = np.asarray(cast(*make_world([], [], [100.0, 100.0, 20.0], 0.0, sees_ground)))
    down = [20, 20 / np.sin(np.pi / 3), 40]  # d_8 … d_10 at −90°, −60°, −30°
    np.testing.assert_allclose(got[7:10], down if sees_ground else [RANGE] * 3, atol=1e-3)
    np.testing.assert_array_equal(np.delete(got, [7, 8, 9]), RANGE)


def test_inside_an_obstacle_every_ray_reports_zero():
    got = np.asarray(cast(*make_world([(0, 0, 5, 50)], [], [1.0, 1.0, 10.0], 0.0)))
    np.testing.assert_array_equal(got, 0.0)


hit_obstacle = jax.jit(lidar.hit_obstacle)


def alone(cyl, box, j):
    """The obstacle lists with every obstacle but number ``j`` (cylinders first) parked."""
    far_cyl, far_box = (FAR, FAR, 1.0, 1.0), ((FAR, FAR, 0.0), (FAR + 1, FAR + 1, 1.0))
    cyl = [c if i == j else far_cyl for i, c in enumerate(cyl)]
    box = [b if N_CYL + i == j else far_box for i, b in enumerate(box)]
    return cyl, box


@settings(max_examples=60, deadline=None)
@given(worlds())
def test_hit_obstacle_matches_one_obstacle_casts(world):
    # Brute force: cast the world with one obstacle at a time (the others parked) and with
    # none (the ground alone); each ray's obstacle is the nearest of those within range that
    # is nearer than the ground.
    cyl, box, pos, yaw, sees_ground = world
    got = np.asarray(hit_obstacle(*make_world(cyl, box, pos, yaw, sees_ground)))
    ground = np.asarray(cast(*make_world([], [], pos, yaw, sees_ground)))
    each = np.array([cast(*make_world(*alone(cyl, box, j), pos, yaw, sees_ground))
                     for j in range(N_CYL + N_BOX)])  # (N, 14)
    nearest = each.min(axis=0)
    want = np.where((nearest < RANGE) & (nearest < ground), each.argmin(axis=0), -1)
    # Rays where an obstacle and the ground (or range) are within a float's rounding of each
    # other may go either way; none of the drawn worlds is built to produce them.
    clear = np.abs(nearest - np.minimum(ground, RANGE)) > 1e-4
    np.testing.assert_array_equal(got[clear], want[clear])
    full = np.asarray(cast(*make_world(cyl, box, pos, yaw, sees_ground)))
    hit = got >= 0
    np.testing.assert_allclose(each[got[hit], np.flatnonzero(hit)], full[hit], rtol=1e-6)


def test_hit_obstacle_names_each_obstacle_of_a_hand_built_scene():
    # A cylinder 20 m ahead, a box 30 m to the left, the ground 10 m below; facing +x.
    state, params = make_world([(20.0, 0.0, 2.0, 40.0)], [((-5.0, 28.0, 0.0), (5.0, 32.0, 40.0))],
                               [0.0, 0.0, 10.0], 0.0)
    got = np.asarray(hit_obstacle(state, params))
    assert got[3] == got[10] == 0  # d_4 = d_11 straight ahead: the cylinder
    assert got[6] == N_CYL  # d_7 to the left (+y): the box, after the 4 cylinders
    assert got[7] == -1  # d_8 straight down: the ground
    assert got[13] == -1  # d_14 straight up: nothing
    assert got[0] == -1  # d_1 to the right: nothing
