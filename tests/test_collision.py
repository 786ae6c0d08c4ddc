"""Swept collision in env.step against dense sampling of the flown path, obstacle motion,
and the outcome flags."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from uavpath.world import env
from uavpath.world.scenario import PRESETS, Motion, ObstacleGroup, Scenario

f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
step = jax.jit(env.step)
reset = jax.jit(env.reset)
GOAL = (390.0, 390.0, 50.0)  # out of reach of every test path, so only obstacles end a step


def place(params, pos, vel=(0, 0, 0), yaw=0.0, xy=None, ovel=None, box_base=None):
    """A state of ``params`` with the UAV and obstacles where the test wants them."""
    _, state = reset(jax.random.PRNGKey(0), params)
    n = params.n_obstacles
    return dataclasses.replace(
        state,
        pos=f32(pos),
        vel=f32(vel),
        yaw=f32(yaw),
        goal=f32(GOAL),
        obstacle_xy=f32(state.obstacle_xy if xy is None else xy),
        obstacle_vel=f32(np.zeros((n, 2)) if ovel is None else ovel),
        box_base=f32(state.box_base if box_base is None else box_base),
    )


def substep_ends(state, action, params):
    """UAV positions at the substep boundaries, by the documented semi-implicit Euler:
    yaw first, then velocity (thrust in the new heading, linear drag, speed cap), then position."""
    p, v, yaw = (np.asarray(x, np.float64) for x in (state.pos, state.vel, state.yaw))
    a = np.clip(action, -1, 1)
    T, n = float(params.control_dt), params.substeps
    dt, m, drag = T / n, float(params.mass), float(params.drag)
    thrust = np.asarray(params.force_scale) * a[:3]
    ends = [p]
    for _ in range(n):
        yaw = yaw - float(params.yaw_gain) * a[3] / T * dt
        fwd, right = np.array([np.cos(yaw), np.sin(yaw)]), np.array([np.sin(yaw), -np.cos(yaw)])
        force = np.append(thrust[0] * fwd + thrust[1] * right, thrust[2])
        v = v + (force - drag * v) / m * dt
        v = v * min(1.0, float(params.max_speed) / max(np.linalg.norm(v), 1e-12))
        p = p + v * dt
        ends.append(p)
    return np.array(ends)


def first_contact(ends, state, params, grow=0.0, samples=400):
    """Time-ordered samples of the path and the first one inside an obstacle inflated by the
    UAV radius (+ ``grow``). Obstacles move along y at their velocity and are reflected where
    their footprint would cross y = 0 or y = 400 (at most one bounce in a period)."""
    n, dt = params.substeps, float(params.control_dt) / params.substeps
    u = np.linspace(0.0, 1.0, samples)
    path = (ends[:-1, None] + u[:, None] * (ends[1:] - ends[:-1])[:, None]).reshape(-1, 3)
    t = ((np.arange(n)[:, None] + u) * dt).reshape(-1)
    ext = np.concatenate([np.asarray(params.cyl_radius), np.asarray(params.box_half)[:, 1]])
    y = np.asarray(state.obstacle_xy)[:, 1] + t[:, None] * np.asarray(state.obstacle_vel)[:, 1]
    y = np.where(y < ext, 2 * ext - y, np.where(y > 400 - ext, 2 * (400 - ext) - y, y))
    xy = np.stack([np.broadcast_to(np.asarray(state.obstacle_xy)[:, 0], y.shape), y], axis=-1)
    rel = path[:, None, :2] - xy  # (samples, obstacles, 2)
    r = float(params.uav_radius) + grow
    nc, z = params.n_cylinders, path[:, 2:3]
    radius, height = np.asarray(params.cyl_radius), np.asarray(params.cyl_height)
    in_cyl = (np.linalg.norm(rel[:, :nc], axis=-1) <= radius + r) & (z >= -r) & (z <= height + r)
    half, base = np.asarray(params.box_half), np.asarray(state.box_base)
    in_box = np.all(np.abs(rel[:, nc:]) <= half[:, :2] + r, axis=-1)
    in_box &= (z >= base - r) & (z <= base + 2 * half[:, 2] + r)
    inside = np.concatenate([in_cyl, in_box], axis=1).any(axis=1)
    return path, (int(np.argmax(inside)) if inside.any() else None)


def probe_params(moving):
    # Two cylinders and two boxes; their sizes are overwritten per example (array leaves, so
    # no recompilation). All four move in the moving variant (own velocities per example).
    sc = Scenario(
        "probe",
        (ObstacleGroup("cylinder", 2, (5.0, 50.0)), ObstacleGroup("box", 2, (5.0, 5.0, 5.0))),
        Motion(1.0, 10.0, "-y") if moving else Motion(),
    )
    return env.make_params(sc)


PARAMS = {False: probe_params(False), True: probe_params(True)}
near = st.floats(-12.0, 12.0)
half = st.floats(0.1, 6.0)


@st.composite
def cases(draw, moving):
    params = PARAMS[moving]
    # Mid-world, or 12 m from the y = 0 wall, where moving obstacles bounce during the period.
    pos = np.array([200.0, draw(st.sampled_from([200.0, 12.0])), 50.0])
    cyl = [
        (draw(near), draw(near), draw(st.floats(0.3, 6.0)), draw(st.floats(30, 70)))
        for _ in range(2)
    ]
    box = [
        ([draw(near), draw(near)], [draw(half) for _ in range(3)], draw(st.floats(30, 60)))
        for _ in range(2)
    ]
    params = dataclasses.replace(
        params,
        cyl_radius=f32([c[2] for c in cyl]),
        cyl_height=f32([c[3] for c in cyl]),
        box_half=f32([b[1] for b in box]),
    )
    xy = pos[:2] + np.array([c[:2] for c in cyl] + [b[0] for b in box])
    ext = np.array([c[2] for c in cyl] + [b[1][1] for b in box])
    xy[:, 1] = np.maximum(xy[:, 1], ext)  # a footprint never starts outside the world
    vy = [draw(st.floats(-40, 40)) if moving else 0.0 for _ in range(4)]
    state = place(
        params,
        pos,
        vel=[draw(st.floats(-12, 12)) for _ in range(3)],
        yaw=draw(st.floats(-np.pi, np.pi)),
        xy=xy,
        ovel=np.column_stack([np.zeros(4), vy]),
        box_base=[b[2] for b in box],
    )
    action = np.array([draw(st.floats(-1, 1)) for _ in range(4)])
    return state, action, params


def check_against_sampling(state, action, params):
    ends = substep_ends(state, action, params)
    path, hit = first_contact(ends, state, params)
    # A path that only grazes an inflated obstacle is decided by rounding, not by geometry:
    # keep only cases where growing or shrinking every obstacle by 1 cm changes neither the
    # verdict nor (by more than 5 cm of path) the contact point.
    _, hit_grown = first_contact(ends, state, params, grow=0.01)
    _, hit_shrunk = first_contact(ends, state, params, grow=-0.01)
    assume((hit_grown is None) == (hit_shrunk is None))
    if hit_grown is not None:
        assume(np.linalg.norm(path[hit_grown] - path[hit_shrunk]) <= 0.05)

    _, new, _, _, _, info = step(jax.random.PRNGKey(1), state, f32(action), params)
    assert bool(info["collision"]) == (hit is not None)
    assert not bool(info["out_of_bounds"]) and not bool(info["success"])
    if hit is None:
        np.testing.assert_allclose(new.pos, ends[-1], atol=2e-3)
    else:  # it stops where it first touched, at rest
        np.testing.assert_allclose(new.pos, path[hit], atol=0.06)
        np.testing.assert_array_equal(new.vel, 0.0)


@settings(max_examples=150, deadline=None)
@given(cases(moving=False))
def test_swept_collision_matches_dense_sampling_static(case):
    check_against_sampling(*case)


@settings(max_examples=100, deadline=None)
@given(cases(moving=True))
def test_swept_collision_matches_dense_sampling_moving(case):
    check_against_sampling(*case)


# ---------------------------------------------------------------------------------------
# No tunnelling through the thinnest obstacle at top speed
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("axis", [0, 1])
def test_no_tunnelling_through_a_thin_wall_at_top_speed(axis):
    size = [60.0, 60.0, 80.0]
    size[axis] = 0.2  # a 20 cm wall across the flight direction
    params = env.make_params(Scenario("wall", (ObstacleGroup("box", 1, tuple(size)),)))
    e = np.eye(3)[axis]
    p0 = np.array([200.0, 200.0, 50.0]) - 100.0 * e
    wall_xy = (p0 + 5.0 * e)[:2]
    yaw = np.pi / 2 * axis  # facing along the axis; full forward thrust holds 20 m/s
    state = place(params, p0, vel=20.0 * e, yaw=yaw, xy=[wall_xy], box_base=[10.0])
    action = f32([1.0, 0.0, 0.0, 0.0])

    # Without the wall the UAV flies 10 m in 5 substeps of 2 m, each longer than the wall
    # inflated by the UAV radius (1.2 m): the substep ends straddle it, none is inside.
    free = dataclasses.replace(state, obstacle_xy=f32([[-1e4, -1e4]]))
    _, free_end, *_ = step(jax.random.PRNGKey(0), free, action, params)
    np.testing.assert_allclose(free_end.pos, p0 + 10.0 * e, atol=1e-3)
    ends = p0[axis] + 2.0 * np.arange(6)
    face, back = p0[axis] + 5.0 - 0.1 - 0.5, p0[axis] + 5.0 + 0.1 + 0.5
    assert not np.any((ends >= face) & (ends <= back))
    assert np.any((ends[:-1] < face) & (ends[1:] > back))

    _, new, _, terminated, _, info = step(jax.random.PRNGKey(0), state, action, params)
    assert bool(info["collision"]) and bool(terminated)
    np.testing.assert_allclose(new.pos, p0 + (face - p0[axis]) * e, atol=1e-3)
    np.testing.assert_array_equal(new.vel, 0.0)


# ---------------------------------------------------------------------------------------
# Moving obstacles (E5–E8)
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["E5", "E6", "E7", "E8"])
def test_moving_obstacles_bounce_between_the_world_walls(name):
    sc = PRESETS[name]
    params = env.make_params(name)
    n_steps, T = 300, float(params.control_dt)

    def rollout(state):
        def body(state, _):
            _, state, *_ = env.step(jax.random.PRNGKey(0), state, jnp.zeros(4), params)
            return state, (state.obstacle_xy, state.obstacle_vel)

        return jax.lax.scan(body, state, None, length=n_steps)[1]

    # Reset outside the rollout's jit, so that step 0 is exactly the state the rollout starts from.
    _, start = jax.vmap(reset, in_axes=(0, None))(
        jax.random.split(jax.random.PRNGKey(3), 3), params
    )
    xy, vel = jax.jit(jax.vmap(rollout))(start)
    xy = np.concatenate([np.asarray(start.obstacle_xy)[:, None], xy], axis=1)
    vel = np.concatenate([np.asarray(start.obstacle_vel)[:, None], vel], axis=1)
    ext = np.asarray(env.obstacle_extent(params))[:, 1]
    lo, hi = ext, 400.0 - ext
    speed = sc.motion.speed
    for x, v in zip(xy, vel, strict=True):
        moving = v[0, :, 1] != 0
        assert moving.sum() == round(sc.motion.fraction * sc.n_obstacles)
        np.testing.assert_allclose(v[0, moving, 1], -speed)  # they start along −y
        np.testing.assert_array_equal(v[:, :, 0], 0.0)
        np.testing.assert_array_equal(x[:, :, 0], np.broadcast_to(x[0, :, 0], x.shape[:2]))
        still = x[:, ~moving]  # the rest stay put (to rounding: no drift builds up)
        np.testing.assert_allclose(still, np.broadcast_to(still[0], still.shape), atol=1e-4)
        assert np.all((x[:, :, 1] >= lo - 1e-3) & (x[:, :, 1] <= hi + 1e-3))
        # Each period: straight on, or reflected off the wall it would have crossed, with the
        # velocity reversed exactly then.
        y, vy = x[:-1, :, 1], v[:-1, :, 1]
        free = y + vy * T
        crossed = (free < lo) | (free > hi)
        expected = np.where(crossed, 2 * np.where(free < lo, lo, hi) - free, free)
        np.testing.assert_allclose(x[1:, :, 1], expected, atol=2e-3)
        np.testing.assert_array_equal(v[1:, :, 1], np.where(crossed, -vy, vy))
        # Long enough that every moving obstacle met both walls.
        assert np.all((crossed & (free < lo)).any(0)[moving])
        assert np.all((crossed & (free > hi)).any(0)[moving])


@pytest.mark.parametrize(
    "uav_y, wall_y, speed, hit",
    [
        (200.0, 201.0, 20.0, True),  # passes through the UAV: 201 → 199
        (200.0, 205.0, 20.0, False),  # still 2.4 m short: 205 → 203
        (0.5, 2.0, 40.0, True),  # on its way to the y = 0 wall: 2 → 0.1, bounce, → 2.2
        (3.0, 2.0, 40.0, False),  # the same bounce, the UAV just behind its turning point
    ],
)
def test_moving_obstacle_sweeping_through_a_hovering_uav(uav_y, wall_y, speed, hit):
    # One 0.1 s period of a single substep; the wall is 20 cm thick along y, 1.2 m inflated.
    thin = ObstacleGroup("box", 1, (60.0, 0.2, 80.0))
    sc = Scenario("sweep", (thin,), Motion(1.0, speed, "-y"))
    params = env.make_params(sc, control_dt=0.1, substeps=1)
    pos = [200.0, uav_y, 50.0]
    state = place(params, pos, xy=[[200.0, wall_y]], ovel=[[0.0, -speed]], box_base=[10.0])
    # The UAV is outside the inflated wall (|Δy| > 0.6) at both ends of the substep, whether
    # the end is taken straight or reflected off y = 0.1 (the wall's half width): a point test
    # would miss every hit case here.
    end = wall_y - 0.1 * speed
    for y in (wall_y, end, 2 * 0.1 - end):
        assert abs(uav_y - y) > 0.6
    _, new, _, _, _, info = step(jax.random.PRNGKey(0), state, jnp.zeros(4), params)
    assert bool(info["collision"]) == hit
    np.testing.assert_allclose(new.pos, pos, atol=1e-4)  # hovering: it never moved


@pytest.mark.parametrize("gap", [2.0, 5.0, 9.0])
def test_terminal_collision_stops_the_obstacles_at_the_contact(gap):
    # E8: a hovering UAV `gap` m ahead (in -y) of a cylinder's surface moving at 20 m/s. The
    # cylinder reaches it within the 0.5 s period; the terminal state must be the contact
    # itself, UAV and obstacles alike: the centre 1 uav_radius from the surface, not inside.
    params = env.make_params("E8")
    n = params.n_obstacles
    r = float(params.cyl_radius[0])
    far = np.column_stack([np.linspace(20.0, 380.0, n), np.full(n, 380.0)])
    far[0] = (200.0, 50.0 + r + gap)
    ovel = np.zeros((n, 2))
    ovel[0] = (0.0, -20.0)
    state = place(params, [200.0, 50.0, 30.0], xy=far, ovel=ovel)
    obs, new, _, terminated, _, info = step(jax.random.PRNGKey(0), state, jnp.zeros(4), params)
    assert bool(info["collision"]) and bool(terminated)
    uav_r = float(params.uav_radius)
    np.testing.assert_allclose(float(info["clearance"]), uav_r, atol=2e-3)
    np.testing.assert_allclose(float(new.obstacle_xy[0, 1]), 50.0 + r + uav_r, atol=2e-3)
    assert float(new.obstacle_vel[0, 1]) == -20.0
    assert float(jnp.min(obs[14:28])) > 0.0  # LIDAR distances: the UAV is outside the obstacle


# ---------------------------------------------------------------------------------------
# Outcome flags
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["E4", "E8"])  # static boxes and cylinders; all moving
def test_outcome_flags_are_mutually_exclusive(name):
    params = env.make_params(name, max_steps=40)
    n_env, n_steps = 16, 150

    def rollout(key):
        k_reset, k_run = jax.random.split(key)
        _, state = env.reset(k_reset, params)

        def body(state, key):
            k_act, k_step = jax.random.split(key)
            action = jax.random.uniform(k_act, (4,), minval=-1.0, maxval=1.0)
            _, state, _, terminated, truncated, info = env.autoreset_step(
                k_step, state, action, params
            )
            flags = jnp.stack(
                [info[k] for k in ("success", "collision", "out_of_bounds", "timeout")]
            )
            return state, (flags, terminated, truncated)

        return jax.lax.scan(body, state, jax.random.split(k_run, n_steps))[1]

    keys = jax.random.split(jax.random.PRNGKey(7), n_env)
    flags, terminated, truncated = map(np.asarray, jax.jit(jax.vmap(rollout))(keys))
    assert flags.sum(-1).max() <= 1
    np.testing.assert_array_equal(terminated, flags[..., :3].any(-1))
    np.testing.assert_array_equal(truncated, flags[..., 3])
    # Not vacuous: episodes did end, by crashing or leaving the band and by running out of time.
    assert flags[..., 1:3].any() and flags[..., 3].any()
