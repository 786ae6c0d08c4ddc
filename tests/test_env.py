"""The functional core: observations, determinism, vmap/jit behaviour, reward terms, outcomes."""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavpath.world import catalog, env
from uavpath.world.observation import ObsLayout
from uavpath.world.scenario import Motion, ObstacleGroup, Scenario

KEY = jax.random.PRNGKey(0)
HOVER = jnp.zeros(4)


def hand_state(params, pos, yaw=0.0, goal=(380.0, 380.0, 50.0), vel=(0.0, 0.0, 0.0), **changes):
    """A reset state moved to a chosen pose (obstacles keep their sampled places unless given)."""
    _, state = env.reset(KEY, params)
    return dataclasses.replace(
        state,
        pos=jnp.asarray(pos, jnp.float32),
        vel=jnp.asarray(vel, jnp.float32),
        yaw=jnp.asarray(yaw, jnp.float32),
        goal=jnp.asarray(goal, jnp.float32),
        **changes,
    )


@functools.partial(jax.jit, static_argnums=(1, 2))
def _rollout(params, n_envs: int, n_steps: int, key):
    def body(states, key):
        k_act, k_step = jax.random.split(key)
        actions = jax.random.uniform(k_act, (n_envs, 4), minval=-1.5, maxval=1.5)
        obs, states, reward, term, trunc, info = env.vector_autoreset_step(
            jax.random.split(k_step, n_envs), states, actions, params
        )
        flags = jnp.stack([info[k] for k in ("success", "collision", "out_of_bounds", "timeout")])
        return states, (obs, info["final_obs"], reward, term, trunc, flags)

    k_reset, k_run = jax.random.split(key)
    obs0, states = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, n_envs), params)
    _, out = jax.lax.scan(body, states, jax.random.split(k_run, n_steps))
    return obs0, out


def test_the_observation_layout_names_where_observe_writes_each_part():
    """ObsLayout's slices, read on a hand-placed UAV (world frame):
    goal offset and velocity over extent and top speed, β / π, d_0 over the diagonal,
    position over half the world, and K empty obstacle rows (E0 has none)."""
    params = env.make_params("E0", obs_frame="world", lidar_rate=True, obs_position=True, obs_obstacles=2)
    layout = ObsLayout.of(params)
    state = hand_state(params, (100.0, 300.0, 60.0), vel=(4.0, -2.0, 1.0), goal=(340.0, 380.0, 40.0))
    obs = np.asarray(env.observe(state, params)[0])
    assert obs.shape == (layout.size,) == (36 + 14 + 3 + 12,)
    assert [name for name, _ in layout.parts()] == ["hit", "dist", "goal", "vel", "beta", "d0", "rate",
                                                    "position", "obstacles"]
    extent = np.array([400.0, 400.0, 100.0])
    np.testing.assert_allclose(obs[layout.part("goal")], np.array([240.0, 80.0, -20.0]) / extent, atol=1e-6)
    np.testing.assert_allclose(obs[layout.part("vel")], np.array([4.0, -2.0, 1.0]) / 20.0, atol=1e-6)
    assert obs[layout.part("beta")][0] == pytest.approx(math.atan2(80.0, 240.0) / math.pi, abs=1e-5)
    assert obs[layout.part("d0")][0] == pytest.approx(math.dist((100, 300, 60), (340, 380, 40)) /
                                                      np.linalg.norm(extent), abs=1e-6)
    np.testing.assert_allclose(obs[layout.part("position")], [-0.5, 0.5, 0.2], atol=1e-6)
    assert not obs[layout.part("obstacles")].any() and layout.part("obstacles").stop == obs.size
    plain = ObsLayout()
    assert plain.size == env.OBS_SIZE == 36 and plain.part("rate") is None
    assert ObsLayout(obs_position=True).part("position") == slice(36, 39)


def random_rollout(params, n_envs: int, n_steps: int, seed: int = 0):
    """Observations, rewards and outcome flags of a batched random-action rollout."""
    return _rollout(params, n_envs, n_steps, jax.random.PRNGKey(seed))


# --- observations ------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name, frame, rate, position, near", [
    ("E0", "body", False, False, 0), ("E4", "world", False, True, 3),
    ("E6", "body", True, True, 0), ("E8", "world", True, False, 0),
    ("E7", "body", True, True, 4),
    ("E1", "body", False, False, 7)])
def test_observations_stay_in_declared_space(name, frame, rate, position, near):
    params = env.make_params(name, obs_frame=frame, max_steps=40, lidar_rate=rate, obs_position=position,
                             obs_obstacles=near)
    low, high = env.observation_bounds(params)
    obs0, (obs, final_obs, reward, *_rest) = random_rollout(params, n_envs=32, n_steps=120)
    for o in (np.asarray(obs0), np.asarray(obs), np.asarray(final_obs)):
        size = 36 + 14 * rate + 3 * position + 6 * near
        assert o.dtype == np.float32 and o.shape[-1] == env.obs_size(params) == size
        assert np.all(o >= low - 1e-6) and np.all(o <= high + 1e-6)
        flags = o[..., :14]
        assert set(np.unique(flags)) <= {0.0, 1.0}
    assert np.all(np.isfinite(np.asarray(reward)))


@pytest.mark.slow
def test_lidar_rate_is_each_rays_change_over_the_last_period():
    # A pillar 20 m ahead (surface) of a UAV flying at it at 8 m/s; a second world has the pillar
    # coming at a hovering UAV at 8 m/s. Either way the forward ray shortens by 8 m · 0.5 s.
    # (The pillar "moves" at 8 m/s along -x: 1 of 1 obstacles, so a step moves it too.)
    sc = Scenario("pillar", (ObstacleGroup("cylinder", 1, (5.0, 100.0)),), Motion(1.0, 8.0, "-x"))
    params = env.make_params(sc, lidar_sees_ground=False, lidar_rate=True)
    plain = env.make_params(sc, lidar_sees_ground=False)
    xy = jnp.asarray([[225.0, 200.0]], jnp.float32)  # heading +x: forward ray along +x
    flying = hand_state(params, pos=(200.0, 200.0, 50.0), vel=(8.0, 0.0, 0.0), obstacle_xy=xy,
                        obstacle_vel=jnp.zeros((1, 2)))
    coming = hand_state(params, pos=(200.0, 200.0, 50.0), obstacle_xy=xy,
                        obstacle_vel=jnp.asarray([[-8.0, 0.0]], jnp.float32))
    for state in (flying, coming):
        obs, dist = env.observe(state, params)
        rate = np.asarray(obs[36:])
        assert obs.shape == (50,)
        np.testing.assert_array_equal(np.asarray(obs[:36]), np.asarray(env.observe(state, plain)[0]))
        forward = int(np.argmin(np.asarray(dist)))
        assert float(dist[forward]) == pytest.approx(20.0, abs=1e-3)
        assert rate[forward] == pytest.approx(-8.0 * 0.5 / 50.0, abs=1e-5)
        # rays that miss the pillar now and one period ago see no change
        assert np.all(rate[np.asarray(dist) >= 50.0] == 0.0)
    # A step of the dynamics agrees: the change after one step is what the next observation reports.
    _, after, *_ = env.step(KEY, coming, HOVER, params)
    d_before = np.asarray(env.observe(coming, params)[1])
    d_after = np.asarray(env.observe(after, params)[1])
    np.testing.assert_allclose(np.asarray(env.observe(after, params)[0][36:]),
                               (d_after - d_before) / 50.0, atol=1e-5)


def test_obs_position_is_the_offset_from_the_worlds_centre_in_the_observation_frame():
    # World 400 x 400 x 100, centre (200, 200, 50); the UAV is (-100, +100, -30) from it, on
    # the band's floor, heading +x (yaw 0): forward = +x, right = -y.
    state_at = dict(pos=(100.0, 300.0, 20.0), yaw=0.0, goal=(300.0, 50.0, 60.0))
    for frame, want in (("world", [-100 / 200, 100 / 200, -30 / 50]),
                        ("body", [-100 / 200, -100 / 200, -30 / 50])):  # (right, forward, up)
        params = env.make_params("E0", obs_frame=frame, lidar_sees_ground=False, obs_position=True,
                                 lidar_rate=True)
        plain = env.make_params("E0", obs_frame=frame, lidar_sees_ground=False, lidar_rate=True)
        state = hand_state(params, **state_at)
        obs = np.asarray(env.observe(state, params)[0])
        assert obs.shape == (53,)
        np.testing.assert_array_equal(obs[:50], np.asarray(env.observe(state, plain)[0]))
        np.testing.assert_allclose(obs[50:], want, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("name, frame, k", [("E6", "body", 4), ("E4", "world", 5), ("E1", "body", 7)])
def test_obs_obstacles_are_the_nearest_obstacles_recomputed_in_float64(name, frame, k):
    """The privileged rows against numpy: each obstacle's nearest surface point (whose distance
    must be the point-to-solid distance), sorted, the K nearest kept (E1 has 5, so rows 6-7 are
    absent), offsets and velocities rotated into the frame by hand."""
    params = env.make_params(name, obs_frame=frame, obs_obstacles=k)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(5), 6), params)
    states = dataclasses.replace(states, pos=states.pos + jnp.asarray([120.0, 90.0, 0.0]))  # among them
    rows = np.asarray(jax.vmap(env.nearest_obstacles, in_axes=(0, None))(states, params), np.float64)
    world, nc = np.asarray(params.world, np.float64), params.n_cylinders
    radius, height = np.asarray(params.cyl_radius, np.float64), np.asarray(params.cyl_height, np.float64)
    half = np.asarray(params.box_half, np.float64)
    for i in range(6):
        p, yaw = np.asarray(states.pos[i], np.float64), float(states.yaw[i])
        xy = np.asarray(states.obstacle_xy[i], np.float64)
        vel = np.asarray(states.obstacle_vel[i], np.float64)
        base = np.asarray(states.box_base[i], np.float64)
        near, dist = [], []
        for j in range(nc):
            d = p[:2] - xy[j]
            rim = xy[j] + d * min(1.0, radius[j] / np.linalg.norm(d))
            near.append(np.r_[rim, np.clip(p[2], 0, height[j])])
            radial, vertical = max(np.linalg.norm(d) - radius[j], 0), max(-p[2], p[2] - height[j], 0)
            dist.append(np.hypot(radial, vertical))
        for j in range(params.n_boxes):
            lo = np.r_[xy[nc + j] - half[j, :2], base[j]]
            hi = np.r_[xy[nc + j] + half[j, :2], base[j] + 2 * half[j, 2]]
            near.append(np.clip(p, lo, hi))
            dist.append(np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0)))
        offset = np.asarray(near) - p
        np.testing.assert_allclose(np.linalg.norm(offset, axis=1), dist, rtol=1e-9, atol=1e-9)
        order = np.argsort(dist)[:k]
        n = len(order)
        assert np.all(rows[i, :n, 0] == 1) and np.all(rows[i, n:] == 0)
        fwd, right = np.array([np.cos(yaw), np.sin(yaw)]), np.array([np.sin(yaw), -np.cos(yaw)])
        o, v = offset[order], vel[order]
        if frame == "body":  # (right, forward, up)
            o, v = np.stack([o[:, :2] @ right, o[:, :2] @ fwd, o[:, 2]], 1), np.stack([v @ right, v @ fwd], 1)
        np.testing.assert_allclose(rows[i, :n, 1:4] * world, o, atol=2e-3)
        np.testing.assert_allclose(rows[i, :n, 4:6], v / 20.0, atol=1e-6)


def test_observation_components_by_hand():
    params = env.make_params("E0", obs_frame="world", lidar_sees_ground=False)
    state = hand_state(
        params, pos=(100.0, 50.0, 40.0), yaw=math.pi / 2, goal=(300.0, 50.0, 60.0), vel=(0.0, 10.0, -4.0)
    )
    obs, dist = env.observe(state, params)
    obs = np.asarray(obs)
    assert np.all(obs[:14] == 0) and np.allclose(obs[14:28], 1.0)  # nothing in range
    np.testing.assert_allclose(obs[28:31], [200 / 400, 0.0, 20 / 100], atol=1e-6)  # eq. 27
    np.testing.assert_allclose(obs[31:34], [0.0, 0.5, -0.2], atol=1e-6)  # eq. 28
    np.testing.assert_allclose(obs[34], 0.5, atol=1e-6)  # goal on the right: β = π/2 (eq. 29)
    diag = math.sqrt(400**2 + 400**2 + 100**2)
    np.testing.assert_allclose(obs[35], math.hypot(200, 20) / diag, atol=1e-6)  # eq. 30
    # In the body frame the goal straight to the right is (+right, 0 forward).
    body = env.make_params("E0", obs_frame="body", lidar_sees_ground=False)
    obs_b, _ = env.observe(state, body)
    np.testing.assert_allclose(np.asarray(obs_b)[28:34], [0.5, 0.0, 0.2, 0.0, 0.5, -0.2], atol=1e-6)


def test_goal_angle_is_unsigned_and_in_range():
    params = env.make_params("E0")
    for yaw, expect in [
        (0.0, 0.0),
        (math.pi / 2, math.pi / 2),
        (-math.pi / 2, math.pi / 2),
        (math.pi, math.pi),
        (math.pi / 4, math.pi / 4),
    ]:
        state = hand_state(params, pos=(100.0, 100.0, 50.0), yaw=yaw, goal=(200.0, 100.0, 50.0))
        assert float(env.goal_angle(state)) == pytest.approx(expect, abs=1e-5)


# --- determinism, vmap, jit -----------------------------------------------------------------
def test_same_key_same_trajectory():
    params = env.make_params("E8", max_steps=30)
    a = random_rollout(params, n_envs=4, n_steps=60, seed=3)
    b = random_rollout(params, n_envs=4, n_steps=60, seed=3)
    c = random_rollout(params, n_envs=4, n_steps=60, seed=4)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.array_equal(np.asarray(a[1][0]), np.asarray(c[1][0]))


@pytest.mark.slow
def test_layout_resampled_each_episode_unless_pinned():
    params = env.make_params("E4")
    _, s1 = env.reset(jax.random.PRNGKey(1), params)
    _, s2 = env.reset(jax.random.PRNGKey(2), params)
    assert not np.allclose(s1.obstacle_xy, s2.obstacle_xy)
    pinned = env.make_params(Scenario.pinned(catalog.get("E4"), 7))
    _, p1 = env.reset(jax.random.PRNGKey(1), pinned)
    _, p2 = env.reset(jax.random.PRNGKey(2), pinned)
    np.testing.assert_array_equal(p1.obstacle_xy, p2.obstacle_xy)
    np.testing.assert_array_equal(p1.box_base, p2.box_base)
    assert not np.allclose(p1.pos, p2.pos)  # start and goal are still sampled


@pytest.mark.slow
def test_vmap_equals_single_runs():
    params = env.make_params("E6", max_steps=15)
    n = 5
    keys = jax.random.split(jax.random.PRNGKey(9), n)
    actions = jax.random.uniform(jax.random.PRNGKey(10), (25, n, 4), minval=-1, maxval=1)
    v_reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    v_step = jax.jit(jax.vmap(env.autoreset_step, in_axes=(0, 0, 0, None)))
    s_reset, s_step = jax.jit(env.reset), jax.jit(env.autoreset_step)
    obs_v, st_v = v_reset(keys, params)
    singles = [s_reset(k, params) for k in keys]
    for t in range(actions.shape[0]):
        step_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys, t)
        obs_v, st_v, r_v, te_v, tr_v, _ = v_step(step_keys, st_v, actions[t], params)
        for i in range(n):
            o, s, r, te, tr, _ = s_step(step_keys[i], singles[i][1], actions[t, i], params)
            singles[i] = (o, s)
            np.testing.assert_allclose(obs_v[i], o, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(r_v[i], r, rtol=1e-5, atol=1e-5)
            assert bool(te_v[i]) == bool(te) and bool(tr_v[i]) == bool(tr)


def test_first_tries_give_the_same_layout():
    # Resets place with a prefix of each obstacle's candidate sequence first: where that
    # succeeds the layout must be the full sampler's, bit for bit.
    params = env.make_params("E4")
    keys = jax.random.split(jax.random.PRNGKey(3), 300)
    full = jax.jit(jax.vmap(lambda k: env.sample_layout(k, params)))(keys)
    few = jax.jit(jax.vmap(lambda k: env.sample_layout(k, params, 4)))(keys)
    ok = np.asarray(few[2])
    assert 0 < ok.sum() < len(ok)  # both cases occur with 4 tries on E4
    for x, y in zip(full[:2], few[:2], strict=True):
        np.testing.assert_array_equal(np.asarray(x)[ok], np.asarray(y)[ok])
    assert np.asarray(full[2]).all()


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, first_try, step_block", [("E5", 16, 1024), ("E5", 1, 1024), ("E5", 16, 16), ("E1", 16, 8)]
)
def test_vector_autoreset_equals_vmapped_autoreset(monkeypatch, name, first_try, step_block):
    # first_try 1: almost every reset chunk needs the full placement; step_block 16: 40 envs
    # step in blocks of 16 with a remainder of 8; E1 has no boxes (zero-size state leaves).
    monkeypatch.setattr(env, "_FIRST_TRY", first_try)
    monkeypatch.setattr(env, "_STEP_BLOCK", step_block)
    params = env.make_params(name, max_steps=10)
    n = 40
    keys = jax.random.split(jax.random.PRNGKey(5), n)
    _, states_a = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    states_b = states_a
    vec = jax.jit(lambda k, s, a: env.vector_autoreset_step(k, s, a, params, reset_chunk=3))
    ref = jax.jit(jax.vmap(env.autoreset_step, in_axes=(0, 0, 0, None)))
    resets = 0
    for t in range(30):
        step_keys = jax.random.split(jax.random.PRNGKey(100 + t), n)
        actions = jax.random.uniform(jax.random.PRNGKey(200 + t), (n, 4), minval=-1, maxval=1)
        oa, states_a, ra, tea, tra, ia = vec(step_keys, states_a, actions)
        ob, states_b, rb, teb, trb, ib = ref(step_keys, states_b, actions, params)
        resets += int(np.sum(np.asarray(tea | tra)))
        # Same values; the two programs may round the last float bit differently.
        for x, y in zip(
            jax.tree.leaves((oa, states_a, ra, ia)), jax.tree.leaves((ob, states_b, rb, ib)), strict=True
        ):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-5)
    assert resets > 3 * 10  # several while-loop rounds of 3 were needed


@pytest.mark.parametrize("name", ["E0", "E1", "E4", "E8"])
def test_zero_state_has_the_shapes_and_dtypes_of_reset(name):
    params = env.make_params(name)
    shapes = jax.eval_shape(env.reset, jax.random.PRNGKey(0), params)[1]
    zeros = env.EnvState.zeros(params)
    assert jax.tree.structure(zeros) == jax.tree.structure(shapes)
    for z, s in zip(jax.tree.leaves(zeros), jax.tree.leaves(shapes), strict=True):
        assert (z.shape, z.dtype) == (s.shape, s.dtype)


@pytest.mark.slow
def test_jit_does_not_retrace_across_steps():
    params = env.make_params("E5")
    traces = []

    def counted_step(key, state, action):
        traces.append(1)
        return env.step(key, state, action, params)

    step = jax.jit(counted_step)
    _, state = env.reset(KEY, params)
    for t in range(20):
        _, state, *_ = step(jax.random.PRNGKey(t), state, jnp.asarray([0.5, 0.1, 0.0, 0.2]))
    assert len(traces) == 1


# --- reward terms (eq. 22–26) -----------------------------------------------------------
def one_pillar(distance_right: float):
    """E0-like world with one cylinder whose surface is ``distance_right`` m right of the UAV."""
    sc = Scenario("pillar", (ObstacleGroup("cylinder", 1, (5.0, 100.0)),))
    params = env.make_params(sc, lidar_sees_ground=False, reward="paper")
    pos = (200.0, 200.0, 50.0)
    # Heading +x: right is −y. The pillar centre is distance_right + radius to the right.
    xy = jnp.asarray([[200.0, 200.0 - distance_right - 5.0]], jnp.float32)
    return params, hand_state(
        params, pos=pos, yaw=0.0, goal=(380.0, 200.0, 50.0), obstacle_xy=xy, obstacle_vel=jnp.zeros((1, 2))
    )


def test_paper_reward_terms_by_hand():
    params, state = one_pillar(distance_right=6.0)
    _, new, reward, term, trunc, info = env.step(KEY, state, HOVER, params)
    terms = {k: float(v) for k, v in info["reward_terms"].items()}
    diag = math.sqrt(400**2 + 400**2 + 100**2)
    assert terms["step"] == pytest.approx(-0.01)  # eq. 23
    assert terms["angle"] == 1.0  # facing the goal: β = 0 < π/2 (eq. 24)
    assert terms["obstacle"] == pytest.approx(-0.1 * (10 - 6), abs=1e-4)  # eq. 25
    assert terms["distance"] == pytest.approx(-0.1 * 180 / diag, abs=1e-6)  # eq. 26
    assert float(reward) == pytest.approx(sum(terms.values()), abs=1e-6)
    assert not bool(term) and not bool(trunc)


def test_angle_term_signs():
    params = env.make_params("E0", reward="paper")
    # Heading +x from (100, 100): goal ahead, exactly abeam (β = π/2), behind, ahead-left.
    for goal_xy, expect in [((300, 100), 1.0), ((100, 300), 0.0), ((20, 150), -1.0), ((150, 300), 1.0)]:
        state = hand_state(params, pos=(100.0, 100.0, 50.0), yaw=0.0, goal=(*goal_xy, 50.0))
        terms = env.step(KEY, state, HOVER, params)[5]["reward_terms"]
        assert float(terms["angle"]) == expect, goal_xy


def test_no_safety_penalty_beyond_d_safe():
    params, state = one_pillar(distance_right=12.0)
    terms = env.step(KEY, state, HOVER, params)[5]["reward_terms"]
    assert float(terms["obstacle"]) == 0.0


def test_collision_and_out_of_bounds_cost_five():
    params, state = one_pillar(distance_right=1.0)
    # Full right thrust from 0.5 m of clearance (1.0 − uav radius) hits the pillar.
    _, _, _, term, _, info = env.step(KEY, state, jnp.asarray([0.0, 1.0, 0.0, 0.0]), params)
    assert bool(term) and bool(info["collision"]) and float(info["reward_terms"]["obstacle"]) == -5.0
    low = hand_state(params, pos=(100.0, 100.0, 20.5), vel=(0.0, 0.0, -5.0))
    _, _, _, term, _, info = env.step(KEY, low, HOVER, params)
    assert bool(term) and bool(info["out_of_bounds"]) and not bool(info["collision"])
    assert float(info["reward_terms"]["obstacle"]) == -5.0


@pytest.mark.parametrize("start_z, thrust", [(95.0, 1.0), (25.0, -1.0)])
def test_band_clamp_holds_the_altitude_at_the_edge_and_flies_on(start_z, thrust):
    params = env.make_params("E0", band_exit="clamp")
    state = hand_state(params, pos=(100.0, 100.0, start_z), vel=(0.0, 0.0, 10.0 * thrust))
    step = jax.jit(env.step)
    edge = 100.0 if thrust > 0 else 20.0
    for _ in range(20):  # full vertical thrust, forward too, for 10 s: would leave the band at once
        _, state, _, term, _, info = step(KEY, state, jnp.asarray([0.3, 0.0, thrust, 0.0]), params)
        assert not bool(term) and not bool(info["out_of_bounds"])
        assert 20.0 <= float(state.pos[2]) <= 100.0
    assert float(state.pos[2]) == edge and abs(float(state.vel[2])) < 1e-3
    assert float(state.pos[0]) > 110.0  # it kept flying along the edge
    # The default reading ends the episode where the band is left.
    default = env.make_params("E0")
    ended = hand_state(default, pos=(100.0, 100.0, start_z), vel=(0.0, 0.0, 10.0 * thrust))
    for _ in range(20):
        _, ended, _, term, _, info = step(KEY, ended, jnp.asarray([0.3, 0.0, thrust, 0.0]), default)
        if bool(term):
            break
    assert bool(info["out_of_bounds"])


def test_band_clamp_still_ends_an_episode_that_leaves_the_world_sideways():
    params = env.make_params("E0", band_exit="clamp")
    state = hand_state(params, pos=(2.0, 100.0, 50.0), yaw=math.pi, vel=(-10.0, 0.0, 0.0))
    _, _, _, term, _, info = env.step(KEY, state, jnp.asarray([1.0, 0.0, 0.0, 0.0]), params)
    assert bool(term) and bool(info["out_of_bounds"])


def test_diameter_reading_halves_every_cylinder_and_its_collisions():
    sc = Scenario("pillar", (ObstacleGroup("cylinder", 1, (10.0, 100.0)),))
    xy = jnp.asarray([[200.0, 192.0]], jnp.float32)  # 8 m right of the UAV: inside radius 10
    for reading, hit in (("radius", True), ("diameter", False)):
        params = env.make_params(sc, lidar_sees_ground=False, cylinder_size=reading)
        assert float(params.cyl_radius[0]) == (10.0 if reading == "radius" else 5.0)
        state = hand_state(params, pos=(200.0, 200.0, 50.0), obstacle_xy=xy, obstacle_vel=jnp.zeros((1, 2)))
        _, _, _, term, _, info = env.step(KEY, state, HOVER, params)
        assert bool(info["collision"]) == hit  # a start inside the pillar collides at once
    assert float(env.make_params("E1", cylinder_size="diameter").cyl_radius[0]) == 7.5


def test_success_bonus_and_sphere_of_diameter_20():
    params = env.make_params("E0")
    goal = (300.0, 300.0, 50.0)
    outside = hand_state(params, pos=(300.0, 289.0, 50.0), yaw=math.pi / 2, goal=goal)
    _, _, _, term, _, info = env.step(KEY, outside, HOVER, params)
    assert not bool(term)  # 11 m from the centre: outside the 20 m sphere
    arriving = hand_state(params, pos=(300.0, 285.0, 50.0), yaw=math.pi / 2, goal=goal, vel=(0.0, 20.0, 0.0))
    _, new, _, term, _, info = env.step(KEY, arriving, jnp.asarray([1.0, 0, 0, 0]), params)
    assert bool(term) and bool(info["success"])
    assert float(info["reward_terms"]["distance"]) == 5.0
    # The episode ends where the path entered the sphere.
    assert float(jnp.linalg.norm(new.pos - jnp.asarray(goal))) == pytest.approx(10.0, abs=1e-3)


def test_progress_reward_is_the_default_and_pays_distance_closed():
    assert env.make_params("E0").reward == "progress"
    params = env.make_params("E0", reward="progress")
    state = hand_state(
        params, pos=(100.0, 100.0, 50.0), yaw=0.0, goal=(300.0, 100.0, 50.0), vel=(10.0, 0.0, 0.0)
    )
    _, new, reward, _, _, info = env.step(KEY, state, jnp.asarray([1.0, 0, 0, 0]), params)
    closed = 200.0 - float(jnp.linalg.norm(new.goal - new.pos))
    terms = info["reward_terms"]
    assert closed > 4.0
    assert float(terms["distance"]) == pytest.approx(0.1 * closed, rel=1e-4)
    assert float(terms["angle"]) == 0.0
    # Hovering earns nothing but the step penalty: no reward to farm by waiting.
    hover = hand_state(params, pos=(100.0, 100.0, 50.0), yaw=0.0, goal=(300.0, 100.0, 50.0))
    assert float(env.step(KEY, hover, HOVER, params)[2]) == pytest.approx(-0.01, abs=1e-6)


def test_paper_reward_pays_hovering_towards_the_goal():
    """The exploit the progress preset exists for: hovering while facing the goal pays +0.9/step."""
    params = env.make_params("E0", reward="paper")
    hover = hand_state(params, pos=(100.0, 100.0, 50.0), yaw=0.0, goal=(300.0, 100.0, 50.0))
    assert float(env.step(KEY, hover, HOVER, params)[2]) > 0.9


def test_timeout_truncates_and_never_terminates():
    params = env.make_params("E0", max_steps=3)
    state = hand_state(params, pos=(200.0, 200.0, 50.0))
    flags = []
    for _ in range(3):
        _, state, _, term, trunc, info = env.step(KEY, state, HOVER, params)
        flags.append((bool(term), bool(trunc), bool(info["timeout"])))
    assert flags == [(False, False, False), (False, False, False), (False, True, True)]


@pytest.mark.parametrize("name", ["E2", "E7"])
def test_outcome_flags_mutually_exclusive(name):
    params = env.make_params(name, max_steps=25)
    _, (_, _, _, term, trunc, flags) = random_rollout(params, n_envs=64, n_steps=80, seed=1)
    flags = np.asarray(flags)  # (T, 4, N)
    assert np.all(flags.sum(axis=1) <= 1)
    np.testing.assert_array_equal(flags[:, :3].any(axis=1), np.asarray(term))
    np.testing.assert_array_equal(flags[:, 3], np.asarray(trunc))
    assert flags[:, 1].any() or flags[:, 2].any()  # random flight does end in crashes


def test_action_out_of_range_is_clipped():
    params = env.make_params("E0")
    state = hand_state(params, pos=(200.0, 200.0, 50.0))
    big = env.step(KEY, state, jnp.asarray([5.0, -7.0, 3.0, 9.0]), params)[1]
    one = env.step(KEY, state, jnp.asarray([1.0, -1.0, 1.0, 1.0]), params)[1]
    np.testing.assert_allclose(big.pos, one.pos)
    np.testing.assert_allclose(big.yaw, one.yaw)


def test_top_speed_is_20():
    params = env.make_params("E0", max_steps=100)
    state = hand_state(params, pos=(50.0, 50.0, 50.0), yaw=math.pi / 4)
    speeds = []
    for _ in range(12):
        _, state, *_ = env.step(KEY, state, jnp.asarray([1.0, 1.0, 0.0, 0.0]), params)
        speeds.append(float(jnp.linalg.norm(state.vel)))
    assert max(speeds) == pytest.approx(20.0, abs=1e-3)
    assert speeds[-1] == pytest.approx(20.0, abs=1e-3)


def test_yaw_changes_by_two_rad_per_step_at_full_rotation():
    params = env.make_params("E0")
    state = hand_state(params, pos=(200.0, 200.0, 50.0), yaw=0.5)
    new = env.step(KEY, state, jnp.asarray([0.0, 0.0, 0.0, 1.0]), params)[1]
    assert float(new.yaw) == pytest.approx(0.5 - 2.0, abs=1e-5)  # α ← α − 2·a_rotation
