"""The functional core of the UAV world: pure ``reset`` and ``step`` over explicit state.

Follows the gymnax pattern::

    params = uavpath.world.env.make_params("E5")
    obs, state = uavpath.world.env.reset(key, params)
    obs, state, reward, terminated, truncated, info = uavpath.world.env.step(key, state, action, params)

Both functions are pure, ``jax.jit``-able and ``jax.vmap``-able over environments and seeds;
``params`` is a pytree whose array leaves may be batched too. Shapes that depend on the
scenario (obstacle counts, substeps) are static fields of :class:`EnvParams`, so each scenario
compiles once. Equation numbers refer to the paper (section IV); ``docs/environment.md`` lists
every interpretation we made.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.world import catalog, geometry, lidar, rng
from uavpath.world.collision import collision_times, exit_times, obstacle_track
from uavpath.world.layout import CANDIDATES, PARK, check_placeable, obstacle_extent, sample_layout
from uavpath.world.observation import OBSTACLE_FEATURES, PAPER_SIZE, ObsLayout
from uavpath.world.params import Array, EnvParams, EnvState, from_scenario
from uavpath.world.scenario import Scenario

__all__ = [
    "ACTION_SIZE", "N_RAYS", "OBS_SIZE", "EnvParams", "EnvState", "autoreset_step", "check_placeable",
    "clearance", "goal_angle", "heading", "make_params", "nearest_obstacles", "obs_size", "obstacle_extent",
    "obstacle_track", "observation_bounds", "observe", "privileged", "privileged_size", "reset",
    "reward_terms", "sample_layout", "step", "vector_autoreset_step",
]

OBS_SIZE = PAPER_SIZE  # the paper's state (eq. 20); obs_size(params) adds the options' parts
ACTION_SIZE = 4
N_RAYS = 14
# Finished episodes reset with the first 16 tries of every obstacle's sequence, which is the
# same layout whenever all obstacles place within them; the rest are redone with all 32.
# Halves a reset's placement work.
_FIRST_TRY = 16
# Batches larger than this step in blocks of it, so that a block's intermediates stay in
# cache (compare N=1024 and N=8192 in benchmarks/env_throughput.py).
_STEP_BLOCK = 1024


def make_params(scenario: str | Scenario = "E1", **env_changes: Any) -> EnvParams:
    """Params for a preset name, a TOML path or a :class:`Scenario`; keywords override EnvConfig."""
    sc = catalog.get(scenario)
    if env_changes:
        sc = sc.with_env(**env_changes)
    return from_scenario(sc)


# ---------------------------------------------------------------------------------------
# Reset
# ---------------------------------------------------------------------------------------
def reset(key: Array, params: EnvParams) -> tuple[Array, EnvState]:
    """Sample a layout, start, goal and heading; return ``(obs (obs_size,), state)``."""
    return _reset(key, params, CANDIDATES)


def _reset(key: Array, params: EnvParams, tries: int) -> tuple[Array, EnvState]:
    """:func:`reset` with ``tries`` placement tries per obstacle (see :func:`sample_layout`)."""
    k_layout, k_uav = rng.split(key)
    if params.layout_seed is not None:
        k_layout = jax.random.PRNGKey(params.layout_seed)
    k_place, k_move = rng.split(k_layout)
    xy, box_base, ok = sample_layout(k_place, params, tries)
    # Exactly n_moving obstacles, chosen uniformly, move along the scenario's axis.
    if 0 < params.n_moving < params.n_obstacles:
        order = jax.random.permutation(k_move, params.n_obstacles)
        moving = jnp.zeros(params.n_obstacles, bool).at[order[: params.n_moving]].set(True)
    else:  # none or all: no draw needed
        moving = jnp.full(params.n_obstacles, params.n_moving > 0)
    moving = moving & (xy[:, 0] > PARK / 2)  # a parked obstacle stays parked
    speed = jnp.where(moving, params.obstacle_speed * params.move_sign, 0.0)
    vel = jnp.zeros((params.n_obstacles, 2)).at[:, params.move_axis].set(speed)
    u = rng.uniform(k_uav, (7,))  # start (3), goal (3), heading: one draw
    pos = params.start_lo + u[:3] * (params.start_hi - params.start_lo)
    goal = params.goal_lo + u[3:6] * (params.goal_hi - params.goal_lo)
    yaw = jnp.pi * (2 * u[6] - 1)
    state = EnvState(
        pos=pos,
        vel=jnp.zeros(3),
        yaw=yaw,
        goal=goal,
        obstacle_xy=xy,
        obstacle_vel=vel,
        box_base=box_base,
        time=jnp.zeros((), jnp.int32),
        layout_ok=ok,
    )
    obs, _ = observe(state, params)
    return obs, state


# ---------------------------------------------------------------------------------------
# Observation (eq. 17–20, normalised by eq. 27–31)
# ---------------------------------------------------------------------------------------
def heading(yaw: Array) -> tuple[Array, Array]:
    """Unit forward and right vectors in the horizontal plane (Fig. 6: forward = body y)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack([c, s]), jnp.stack([s, -c])


def goal_angle(state: EnvState) -> Array:
    """β ∈ [0, π]: horizontal angle between the heading and the direction to the goal."""
    fwd, right = heading(state.yaw)
    rel = state.goal[:2] - state.pos[:2]
    return jnp.abs(jnp.arctan2(-rel @ right, rel @ fwd))


def _to_frame(v: Array, yaw: Array, frame: str) -> Array:
    if frame == "world":
        return v
    fwd, right = heading(yaw)
    return jnp.stack([v[:2] @ right, v[:2] @ fwd, v[2]])  # (right, forward, up) = body (x, y, z)


def obs_size(params: EnvParams) -> int:
    """The observation's length with ``params``' options (:class:`~uavpath.world.observation.ObsLayout`)."""
    return ObsLayout.of(params).size


def observe(state: EnvState, params: EnvParams) -> tuple[Array, Array]:
    """The normalised state of eq. 20 (36 values; :func:`obs_size` with the options) and the raw LIDAR
    distances (14,) in metres, in the order of :class:`~uavpath.world.observation.ObsLayout`.

    Layout: ``[ξ_1..ξ_14, d_1..d_14, Δx, Δy, Δz, v_x, v_y, v_z, β, d_0]`` where ``ξ`` are hit
    flags (eq. 17), ``d_i / range`` (eq. 31), ``Δ = (target − position) / extent`` (eq. 27),
    ``v / v_max`` (eq. 28), ``β / π`` (eq. 29) and ``d_0 / diagonal`` (eq. 30). With
    ``obs_frame="body"`` Δ and v are expressed along (right, forward, up).

    ``obs_position`` then appends the UAV's offset from the world's centre over half the world
    size, in the observation frame: ``[-√2, √2]`` horizontally in the body frame, ``[-1, 1]``
    otherwise. The paper's state only has the goal relative to the UAV, so a policy cannot
    tell how close it flies to the flight band's floor or to a wall.

    ``lidar_rate`` appends ``(d_i − d_i^prev) / range`` in [−1, 1]: the change of each ray
    over the last control period, with ``d^prev`` cast along the current rays from one period
    earlier at the current velocities (UAV and obstacles). That is what differencing two LIDAR
    frames gives, exactly while nothing accelerates or bounces, without keeping a frame in the
    state (so reset and autoreset stay as they are); at reset it is the frame the same motion
    would have seen.

    ``obs_obstacles = K`` then appends the K obstacles nearest to the UAV (:func:`nearest_obstacles`),
    6 values each: privileged state that no sensor of the UAV gives, for measuring what
    perfect perception would be worth.
    """
    dist = lidar.cast(state, params)
    rate = []
    if params.lidar_rate:
        before = dataclasses.replace(
            state, pos=state.pos - state.vel * params.control_dt,
            obstacle_xy=state.obstacle_xy - state.obstacle_vel * params.control_dt,
        )
        rate = [(dist - lidar.cast(before, params)) / params.lidar_range]
    hit = (dist < params.lidar_range).astype(jnp.float32)
    rel = state.goal - state.pos
    d0 = jnp.linalg.norm(rel)
    extent = params.world  # k_max − k_min per axis, eq. 27
    position = []
    if params.obs_position:
        position = [_to_frame(state.pos - extent / 2, state.yaw, params.obs_frame) / (extent / 2)]
    obs = jnp.concatenate(
        [
            hit,
            dist / params.lidar_range,
            _to_frame(rel, state.yaw, params.obs_frame) / extent,
            _to_frame(state.vel, state.yaw, params.obs_frame) / params.max_speed,
            (goal_angle(state) / jnp.pi)[None],
            (d0 / jnp.linalg.norm(params.world))[None],
            *rate,
            *position,
            *([nearest_obstacles(state, params).ravel()] if params.obs_obstacles else []),
        ]
    )
    return obs.astype(jnp.float32), dist


def nearest_obstacles(state: EnvState, params: EnvParams, k: int | None = None) -> Array:
    """The ``k`` (default ``params.obs_obstacles``) obstacles nearest to the UAV, nearest first: ``(k, 6)``.

    Each row is ``[present, o_1, o_2, o_3, u_1, u_2]``: ``o`` the offset from the UAV to the
    obstacle's nearest surface point over the world size and ``u`` the obstacle's horizontal
    velocity over ``max_speed`` (clipped to [−1, 1]), both in the observation frame; nearest
    by the length of ``o`` in metres. Rows past the scenario's obstacles, and obstacles that
    could not be placed (parked outside the world), are all zeros.
    """
    k, nc = params.obs_obstacles if k is None else k, params.n_cylinders
    p, xy = state.pos, state.obstacle_xy
    away = p[:2] - xy[:nc]
    r = jnp.linalg.norm(away, axis=-1, keepdims=True)
    rim = xy[:nc] + away * jnp.minimum(1.0, params.cyl_radius[:, None] / jnp.maximum(r, 1e-9))
    cyl = jnp.concatenate([rim, jnp.clip(p[2], 0.0, params.cyl_height)[:, None]], axis=-1)
    lo, hi = geometry.box_bounds(xy[nc:], params.box_half, state.box_base)
    offset = jnp.concatenate([cyl, jnp.clip(p, lo, hi)]) - p  # (N, 3) to the nearest surface points
    present = xy[:, 0] > PARK / 2
    vel = jnp.concatenate([state.obstacle_vel, jnp.zeros((params.n_obstacles, 1))], axis=-1)
    if params.n_obstacles < k:  # pad to K rows that are never present
        pad = k - params.n_obstacles
        offset, vel = jnp.pad(offset, ((0, pad), (0, 0))), jnp.pad(vel, ((0, pad), (0, 0)))
        present = jnp.pad(present, (0, pad))
    order = jnp.argsort(jnp.where(present, jnp.linalg.norm(offset, axis=-1), jnp.inf))[:k]
    frame = jax.vmap(lambda v: _to_frame(v, state.yaw, params.obs_frame))
    bound = np.sqrt(2.0) if params.obs_frame == "body" else 1.0
    o = jnp.clip(frame(offset[order]) / params.world, -bound, bound)
    u = jnp.clip(frame(vel[order])[:, :2] / params.max_speed, -1.0, 1.0)
    on = present[order]
    return jnp.where(on[:, None], jnp.concatenate([on[:, None].astype(o.dtype), o, u], axis=-1), 0.0)


def privileged(state: EnvState, params: EnvParams) -> Array:
    """What an asymmetric critic reads beside the observation (``critic_obstacles = K``): the rows
    of :func:`nearest_obstacles` for the K nearest obstacles, flat, ``(6 K,)``; exactly the part
    that ``obs_obstacles = K`` appends to the observation."""
    return nearest_obstacles(state, params, params.critic_obstacles).ravel()


def privileged_size(params: EnvParams) -> int:
    """The length of :func:`privileged` (0 without ``critic_obstacles``)."""
    return OBSTACLE_FEATURES * params.critic_obstacles


def observation_bounds(params: EnvParams) -> tuple[np.ndarray, np.ndarray]:
    """Tight ``(low, high)`` of the observation vector, for ``gymnasium.spaces.Box``."""
    rel_xy = np.sqrt(2.0) if params.obs_frame == "body" else 1.0  # a rotated vector can be longer
    rates = np.ones(N_RAYS * bool(params.lidar_rate))
    position = np.array([rel_xy, rel_xy, 1.0] if params.obs_position else [])
    paper_low = [-rel_xy, -rel_xy, -1.0, -1.0, -1.0, -1.0, 0.0, 0.0]
    paper_high = [rel_xy, rel_xy, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    k = params.obs_obstacles
    obstacle_high = np.tile([1.0, rel_xy, rel_xy, 1.0, 1.0, 1.0], k)
    obstacle_low = -obstacle_high * np.tile([0.0, 1, 1, 1, 1, 1], k)
    low = np.concatenate([np.zeros(28), paper_low, -rates, -position, obstacle_low])
    high = np.concatenate([np.ones(28), paper_high, rates, position, obstacle_high])
    return low.astype(np.float32), high.astype(np.float32)


# ---------------------------------------------------------------------------------------
# Step
# ---------------------------------------------------------------------------------------
def _integrate(state: EnvState, a: Array, params: EnvParams) -> tuple[Array, Array, Array]:
    """Semi-implicit Euler over the control period: positions (K + 1, 3), velocities (K, 3)
    and headings (K,) of the K substeps. Force = body-frame thrust rotated by the heading,
    minus linear drag; the speed is clipped to ``max_speed`` after each substep. With
    ``band_exit="clamp"`` a substep that would leave the flight band ends at its edge (its
    vertical speed cut to what reaches the edge)."""
    n_sub = params.substeps
    dt = params.control_dt / n_sub
    # α ← α − 2·a_rotation per control step (eq. 21), spread evenly over the substeps.
    yaws = state.yaw - params.yaw_gain * a[3] * jnp.arange(1, n_sub + 1) / n_sub
    fwd, right = heading(yaws)  # (2, K) each
    thrust = params.force_scale * a[:3]  # (forward, right, up)
    force = jnp.stack(
        [
            thrust[0] * fwd[0] + thrust[1] * right[0],
            thrust[0] * fwd[1] + thrust[1] * right[1],
            jnp.broadcast_to(thrust[2], yaws.shape),
        ],
        axis=-1,
    )  # (K, 3)
    v, z = state.vel, state.pos[2]
    per_substep: list[Array] = []
    for k in range(n_sub):  # sequential because of the speed clip
        v = v + (force[k] - params.drag * v) / params.mass * dt
        v = v * jnp.minimum(1.0, params.max_speed / jnp.maximum(jnp.linalg.norm(v), 1e-12))
        if params.band_exit == "clamp":
            z_next = jnp.clip(z + v[2] * dt, params.band[0], params.band[1])
            v = v.at[2].set(jnp.where(z_next == z + v[2] * dt, v[2], (z_next - z) / dt))
            z = z_next
        per_substep.append(v)
    vels = jnp.stack(per_substep)
    pos = jnp.concatenate([state.pos[None], state.pos + jnp.cumsum(vels * dt, axis=0)])
    if params.band_exit == "clamp":  # the cumulative sum must not round past the edge
        pos = pos.at[:, 2].set(jnp.clip(pos[:, 2], params.band[0], params.band[1]))
    return pos, vels, yaws


def step(
    key: Array, state: EnvState, action: Array, params: EnvParams
) -> tuple[Array, EnvState, Array, Array, Array, dict[str, Any]]:
    """Advance one control period.

    ``action = (a_forward, a_right, a_up, a_rotation)`` (eq. 21) is clipped to [−1, 1].
    The period is integrated in ``substeps`` semi-implicit Euler steps; each straight substep
    segment is swept against every obstacle (moving ones in their own frame), the goal
    sphere and the world box, all substeps at once. The first event ends the episode at the
    point and the time where it happened: the UAV and the moving obstacles stop there.

    Returns ``(obs, state, reward, terminated, truncated, info)``; ``info`` holds the
    outcome flags ``success``, ``collision``, ``out_of_bounds``, ``timeout`` (mutually
    exclusive), the reward terms, the distance to the goal, the nearest obstacle surface
    (``clearance``) and the distance flown (``travelled``), and with ``critic_obstacles`` the
    :func:`privileged` rows of the state the step ended in (``privileged``).
    """
    del key  # the dynamics are deterministic; kept for the gymnax signature
    a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
    n_sub = params.substeps
    pos, vels, yaws = _integrate(state, a, params)
    times = params.control_dt * jnp.arange(n_sub + 1) / n_sub
    t_coll, xy, ovel = collision_times(pos, state, times, params)
    events = jnp.stack(
        [
            t_coll,
            exit_times(pos[:-1], pos[1:], params),
            geometry.sphere_entry(pos[:-1], pos[1:], state.goal, params.goal_radius),
        ],
        axis=-1,
    )  # (K, 3): collision, out of bounds, success
    # Earliest event over substeps; ties go to the lower index (collision before success).
    clock = jnp.arange(n_sub)[:, None] + events
    first = jnp.argmin(clock.reshape(-1))
    k, kind = first // 3, first % 3
    happened = jnp.isfinite(clock.reshape(-1)[first])
    t_k = jnp.where(happened, events[k, kind], 1.0)
    last = jnp.where(happened, k, n_sub - 1)
    seg = jnp.linalg.norm(pos[1:] - pos[:-1], axis=-1)
    travelled = jnp.sum(jnp.where(jnp.arange(n_sub) < last, seg, 0.0)) + t_k * seg[last]
    end = pos[last] + t_k * (pos[last + 1] - pos[last])
    if params.n_moving:  # the episode ends at the event: obstacles stop there too
        t_event = times[last] + t_k * (times[last + 1] - times[last])
        xy_event, vel_event, _, _ = obstacle_track(
            state.obstacle_xy, state.obstacle_vel, t_event[None], params
        )
        xy = jnp.where(happened, xy_event[0], xy)
        ovel = jnp.where(happened, vel_event[0], ovel)

    time = state.time + 1
    new_state = dataclasses.replace(
        state,
        pos=end,
        vel=jnp.where(happened, 0.0, vels[-1]),
        yaw=jnp.where(happened, yaws[last], yaws[-1]),
        obstacle_xy=xy,
        obstacle_vel=ovel,
        time=time,
    )
    obs, dist = observe(new_state, params)
    collision = happened & (kind == 0)
    out_of_bounds = happened & (kind == 1)
    success = happened & (kind == 2)
    terminated = happened
    truncated = (time >= params.max_steps) & ~terminated
    d_before = jnp.linalg.norm(state.goal - state.pos)
    d_after = jnp.linalg.norm(new_state.goal - end)
    terms = reward_terms(new_state, params, dist, d_before, d_after, collision | out_of_bounds, success)
    reward = terms["step"] + terms["angle"] + terms["obstacle"] + terms["distance"]
    info = {
        "success": success,
        "collision": collision,
        "out_of_bounds": out_of_bounds,
        "timeout": truncated,
        "reward_terms": terms,
        "distance_to_goal": d_after,
        "clearance": clearance(new_state, params),
        "travelled": travelled,
    }
    if params.critic_obstacles:  # static: the step without the option is unchanged
        info["privileged"] = privileged(new_state, params)
    return obs, new_state, reward.astype(jnp.float32), terminated, truncated, info


# ---------------------------------------------------------------------------------------
# Reward (eq. 22–26) and the `progress` alternative
# ---------------------------------------------------------------------------------------
def reward_terms(
    state: EnvState,
    params: EnvParams,
    lidar_dist: Array,
    d_before: Array,
    d_after: Array,
    crashed: Array,
    success: Array,
) -> dict[str, Array]:
    """The four terms of eq. 22 after a step, as a dict ``step, angle, obstacle, distance``.

    ``paper`` (eq. 23–26): −0.01 per step; ±1 for facing towards / away from the goal (0 at
    β = π/2); −0.1·(d_safe − d_min) within d_safe of the nearest LIDAR return, −5 on a crash
    (collision or leaving the band); +5 on success, else −0.1·d_0/diagonal.

    ``progress``: the same step, safety, crash and success terms, no angle term, and a
    potential-based distance term ``progress_scale · (d_before − d_after)``, which cannot be
    farmed by hovering.
    """
    d_min = jnp.min(lidar_dist)
    near = d_min < params.d_safe
    obstacle = jnp.where(
        crashed,
        -params.collision_penalty,
        jnp.where(near, -params.safety_scale * (params.d_safe - d_min), 0.0),
    )
    step_term = -params.step_penalty * jnp.ones(())
    if params.reward == "paper":
        fwd, _ = heading(state.yaw)
        angle = jnp.sign(fwd @ (state.goal[:2] - state.pos[:2]))
        shaping = -params.distance_scale * d_after / jnp.linalg.norm(params.world)
    else:
        angle = jnp.zeros(())
        shaping = params.progress_scale * (d_before - d_after)
    distance = jnp.where(success, params.success_bonus, shaping)
    return {"step": step_term, "angle": angle, "obstacle": obstacle, "distance": distance}


def clearance(state: EnvState, params: EnvParams) -> Array:
    """Distance from the UAV centre to the nearest obstacle surface (inf without obstacles)."""
    nc = params.n_cylinders
    xy = state.obstacle_xy
    d_cyl = geometry.point_cylinder_distance(state.pos, xy[:nc], params.cyl_radius, 0.0, params.cyl_height)
    lo, hi = geometry.box_bounds(xy[nc:], params.box_half, state.box_base)
    d_box = geometry.point_box_distance(state.pos, lo, hi)
    return jnp.min(jnp.concatenate([d_cyl, d_box, jnp.full((1,), jnp.inf)]))


def autoreset_step(key: Array, state: EnvState, action: Array, params: EnvParams):
    """:func:`step`, then a fresh :func:`reset` where the episode ended (same-step autoreset).

    The returned obs/state are the reset ones for finished episodes; the true last
    observation is ``info["final_obs"]`` (needed to bootstrap truncated episodes). Under
    ``vmap`` the reset is computed for every environment; for batches prefer
    :func:`vector_autoreset_step`, which resets only the finished ones.
    """
    k_step, k_reset = rng.split(key)
    obs, next_state, reward, terminated, truncated, info = step(k_step, state, action, params)
    done = terminated | truncated
    obs_reset, state_reset = reset(k_reset, params)
    pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731
    out_state = jax.tree.map(pick, state_reset, next_state)
    info = dict(info, final_obs=obs)
    return pick(obs_reset, obs), out_state, reward, terminated, truncated, info


def _in_blocks(f, xs):
    """``f(*xs)`` for a batched ``f``, run ``_STEP_BLOCK`` rows at a time (``lax.map``)."""
    n = jax.tree.leaves(xs)[0].shape[0]
    if n <= _STEP_BLOCK:
        return f(*xs)
    blocks, rest = divmod(n, _STEP_BLOCK)
    cut = blocks * _STEP_BLOCK
    # Explicit shapes, not lax.map's batch_size: a leaf may have a zero-size axis (no boxes).
    head = jax.tree.map(lambda x: x[:cut].reshape((blocks, _STEP_BLOCK) + x.shape[1:]), xs)
    out = jax.tree.map(lambda y: y.reshape((cut,) + y.shape[2:]), jax.lax.map(lambda x: f(*x), head))
    if rest:
        tail = f(*jax.tree.map(lambda x: x[cut:], xs))
        out = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), out, tail)
    return out


def vector_autoreset_step(
    keys: Array, states: EnvState, actions: Array, params: EnvParams, reset_chunk: int = 0
):
    """Batched :func:`autoreset_step` over N environments that resets only finished ones.

    Gives exactly ``vmap(autoreset_step)(keys, states, actions, params)`` but samples new
    layouts only for the environments whose episode ended, ``reset_chunk`` at a time in a
    ``while_loop`` (0: N // 32, at least 16), since a reset costs far more than a step. A
    chunk first places obstacles with the first ``_FIRST_TRY`` candidates of each; only when
    one of its layouts fails that way is the chunk redone with all of them (the same
    layouts either way). Batches above ``_STEP_BLOCK`` environments step block by block.

    Args:
      keys: (N, 2) one PRNG key per environment; states, actions: batched over N.
    """
    n = actions.shape[0]
    chunk = min(n, reset_chunk or max(16, n // 32))
    # step ignores its key, so the per-env split (k_step, k_reset) of autoreset_step is done
    # only for the environments that reset (the same keys; a split costs a threefry call).
    obs, next_states, reward, terminated, truncated, info = _in_blocks(
        jax.vmap(lambda k, s, a: step(k, s, a, params)), (keys, states, actions)
    )
    info = dict(info, final_obs=obs)

    def pending(carry):
        return jnp.any(carry[2])

    def reset_some(carry):
        obs, st, todo = carry
        idx = jnp.nonzero(todo, size=chunk, fill_value=n)[0]
        k_reset = jax.vmap(rng.split)(keys[jnp.minimum(idx, n - 1)])[:, 1]
        obs_r, st_r = jax.vmap(lambda k: _reset(k, params, _FIRST_TRY))(k_reset)
        retry = jnp.any(~st_r.layout_ok & (idx < n))
        # A while_loop of at most one turn, not a cond: under a vmap over seeds a cond would
        # run both branches every time; this runs the full placement only when one needs it.
        obs_r, st_r, _ = jax.lax.while_loop(
            lambda c: c[2],
            lambda c: (*jax.vmap(reset, in_axes=(0, None))(k_reset, params), False),
            (obs_r, st_r, retry),
        )
        put = lambda a, b: a.at[idx].set(b, mode="drop")  # noqa: E731
        return put(obs, obs_r), jax.tree.map(put, st, st_r), todo.at[idx].set(False, mode="drop")

    done = terminated | truncated
    obs, next_states, _ = jax.lax.while_loop(pending, reset_some, (obs, next_states, done))
    return obs, next_states, reward, terminated, truncated, info
