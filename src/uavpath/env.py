"""The functional core of the UAV world: pure ``reset`` and ``step`` over explicit state.

Follows the gymnax pattern::

    params = uavpath.env.make_params("E5")
    obs, state = uavpath.env.reset(key, params)
    obs, state, reward, terminated, truncated, info = uavpath.env.step(key, state, action, params)

Both functions are pure, ``jax.jit``-able and ``jax.vmap``-able over environments and seeds;
``params`` is a pytree whose array leaves may be batched too. Shapes that depend on the
scenario (obstacle counts, substeps) are static fields of :class:`EnvParams`, so each scenario
compiles once. Equation numbers refer to the paper (section IV); ``docs/environment.md`` lists
every interpretation we made.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from uavpath import geometry, lidar
from uavpath.scenario import DIRECTIONS, Scenario, get

Array = jax.Array
OBS_SIZE = 36
ACTION_SIZE = 4
_PARK = -1.0e4  # where an obstacle that could not be placed is put: far outside the world
_CANDIDATES = 64  # placement tries per obstacle


def _static(default: Any = dataclasses.MISSING) -> Any:
    return field(default=default, metadata={"static": True})


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class EnvParams:
    """Everything ``reset`` and ``step`` need besides state and key. Build with :func:`make_params`."""

    # Obstacle shapes (positions are sampled per episode and live in the state).
    cyl_radius: Array  # (Nc,)
    cyl_height: Array  # (Nc,)
    box_half: Array  # (Nb, 3) half of length × width × height
    # World and regions.
    world: Array  # (3,) size
    band: Array  # (2,) flight band [z_low, z_high]
    start_lo: Array
    start_hi: Array
    goal_lo: Array
    goal_hi: Array
    goal_radius: Array
    region_margin: Array
    obstacle_gap: Array
    # UAV.
    uav_radius: Array
    mass: Array
    drag: Array
    force_scale: Array  # (3,)
    yaw_gain: Array
    max_speed: Array
    control_dt: Array
    lidar_range: Array
    # Reward.
    d_safe: Array
    step_penalty: Array
    safety_scale: Array
    collision_penalty: Array
    success_bonus: Array
    distance_scale: Array
    progress_scale: Array
    # Obstacle motion.
    obstacle_speed: Array
    move_sign: Array
    # Static: they change shapes or control flow.
    substeps: int = _static(5)
    max_steps: int = _static(1000)
    n_moving: int = _static(0)
    move_axis: int = _static(1)
    layout_seed: int | None = _static(None)
    lidar_sees_ground: bool = _static(True)
    reward: str = _static("paper")
    obs_frame: str = _static("body")

    @property
    def n_cylinders(self) -> int:
        return self.cyl_radius.shape[-1]

    @property
    def n_boxes(self) -> int:
        return self.box_half.shape[-2]

    @property
    def n_obstacles(self) -> int:
        return self.n_cylinders + self.n_boxes


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class EnvState:
    pos: Array  # (3,) UAV position
    vel: Array  # (3,) world-frame velocity
    yaw: Array  # () heading, radians from +x, counter-clockwise
    goal: Array  # (3,) centre of the goal sphere
    obstacle_xy: Array  # (N, 2) cylinder centres, then box centres
    obstacle_vel: Array  # (N, 2)
    box_base: Array  # (Nb,) bottom height of each box
    time: Array  # () int32 control steps taken
    layout_ok: Array  # () bool: every obstacle found a place


def make_params(scenario: str | Scenario = "E1", **env_changes: Any) -> EnvParams:
    """Params for a preset name, a TOML path or a :class:`Scenario`; keywords override EnvConfig."""
    sc = get(scenario)
    if env_changes:
        sc = sc.with_env(**env_changes)
    cfg = sc.env
    cyl = [g for g in sc.obstacles if g.kind == "cylinder" for _ in range(g.count)]
    box = [g for g in sc.obstacles if g.kind == "box" for _ in range(g.count)]
    f32 = lambda x: jnp.asarray(x, dtype=jnp.float32)  # noqa: E731
    axis, sign = DIRECTIONS[sc.motion.direction]
    return EnvParams(
        cyl_radius=f32([g.size[0] for g in cyl]).reshape(-1),
        cyl_height=f32([g.size[1] for g in cyl]).reshape(-1),
        box_half=f32([[s / 2 for s in g.size] for g in box]).reshape(-1, 3),
        world=f32(cfg.world_size),
        band=f32(cfg.flight_band),
        start_lo=f32([r[0] for r in cfg.start_region]),
        start_hi=f32([r[1] for r in cfg.start_region]),
        goal_lo=f32([r[0] for r in cfg.goal_region]),
        goal_hi=f32([r[1] for r in cfg.goal_region]),
        goal_radius=f32(cfg.goal_radius),
        region_margin=f32(cfg.region_margin),
        obstacle_gap=f32(cfg.obstacle_gap),
        uav_radius=f32(cfg.uav_radius),
        mass=f32(cfg.mass),
        drag=f32(cfg.drag),
        force_scale=f32(cfg.force_scale),
        yaw_gain=f32(cfg.yaw_gain),
        max_speed=f32(cfg.max_speed),
        control_dt=f32(cfg.control_dt),
        lidar_range=f32(cfg.lidar_range),
        d_safe=f32(cfg.d_safe),
        step_penalty=f32(cfg.step_penalty),
        safety_scale=f32(cfg.safety_scale),
        collision_penalty=f32(cfg.collision_penalty),
        success_bonus=f32(cfg.success_bonus),
        distance_scale=f32(cfg.distance_scale),
        progress_scale=f32(cfg.progress_scale),
        obstacle_speed=f32(sc.motion.speed),
        move_sign=f32(sign),
        substeps=cfg.substeps,
        max_steps=cfg.max_steps,
        n_moving=sc.n_moving,
        move_axis=axis,
        layout_seed=sc.layout_seed,
        lidar_sees_ground=cfg.lidar_sees_ground,
        reward=cfg.reward,
        obs_frame=cfg.obs_frame,
    )


# ---------------------------------------------------------------------------------------
# Layout sampling
# ---------------------------------------------------------------------------------------
def _footprints(params: EnvParams) -> tuple[Array, Array]:
    """Horizontal footprint of every obstacle as (half extents (N, 2), corner radius (N,))."""
    half = jnp.concatenate([jnp.zeros((params.n_cylinders, 2)), params.box_half[:, :2]])
    radius = jnp.concatenate([params.cyl_radius, jnp.zeros(params.n_boxes)])
    return half, radius


def obstacle_extent(params: EnvParams) -> Array:
    """(N, 2) half-width of every obstacle's footprint along x and y."""
    half, radius = _footprints(params)
    return half + radius[:, None]


def sample_layout(key: Array, params: EnvParams) -> tuple[Array, Array, Array]:
    """Place every obstacle uniformly at random without overlap, sequentially.

    Each obstacle tries ``_CANDIDATES`` uniform positions inside the world and takes the
    first that keeps ``obstacle_gap`` from every obstacle already placed and
    ``region_margin`` from the start and goal regions. Box base heights are uniform in
    ``[band_low, world_height − height]`` ("positioned in mid-air").

    Returns:
      ``(xy (N, 2), box_base (Nb,), ok ())``; an obstacle with no free candidate is parked far
      outside the world and ``ok`` is False (scenario validation makes this practically
      impossible for accepted scenarios; :func:`check_placeable` measures it).
    """
    n = params.n_obstacles
    half, radius = _footprints(params)
    extent = half + radius[:, None]
    zones_c = jnp.stack([(params.start_lo + params.start_hi)[:2], (params.goal_lo + params.goal_hi)[:2]]) / 2
    zones_h = jnp.stack([(params.start_hi - params.start_lo)[:2], (params.goal_hi - params.goal_lo)[:2]]) / 2
    k_xy, k_z = jax.random.split(key)

    def place(placed, inputs):
        i, key = inputs
        u = jax.random.uniform(key, (_CANDIDATES, 2))
        lo, hi = extent[i], params.world[:2] - extent[i]
        cand = lo + u * (hi - lo)  # (K, 2)
        gap_obs = geometry.footprint_gap(
            cand[:, None], half[i], radius[i], placed[None], half[None], radius[None]
        )  # (K, N); unplaced obstacles sit at _PARK and never conflict
        gap_zone = geometry.footprint_gap(cand[:, None], half[i], radius[i], zones_c, zones_h, 0.0)
        free = jnp.all(gap_obs >= params.obstacle_gap, axis=1) & jnp.all(
            gap_zone >= params.region_margin, axis=1
        )
        first = jnp.argmax(free)
        ok = free[first]
        xy = jnp.where(ok, cand[first], _PARK)
        return placed.at[i].set(xy), ok

    xy = jnp.full((n, 2), _PARK, dtype=jnp.float32)
    oks = jnp.ones((1,), bool)
    if n:
        xy, oks = jax.lax.scan(place, xy, (jnp.arange(n), jax.random.split(k_xy, n)))
    box_h = 2 * params.box_half[:, 2]
    base_lo = jnp.broadcast_to(params.band[0], box_h.shape)
    base_hi = params.world[2] - box_h
    box_base = base_lo + jax.random.uniform(k_z, box_h.shape) * (base_hi - base_lo)
    return xy, box_base, jnp.all(oks)


def check_placeable(params: EnvParams, trials: int = 256, seed: int = 0) -> float:
    """Fraction of ``trials`` sampled layouts in which every obstacle found a place."""
    keys = jax.random.split(jax.random.PRNGKey(seed), trials)
    oks = jax.jit(jax.vmap(lambda k: sample_layout(k, params)[2]))(keys)
    return float(np.mean(np.asarray(oks)))


# ---------------------------------------------------------------------------------------
# Reset
# ---------------------------------------------------------------------------------------
def reset(key: Array, params: EnvParams) -> tuple[Array, EnvState]:
    """Sample a layout, start, goal and heading; return ``(obs (36,), state)``."""
    k_layout, k_start, k_goal, k_yaw = jax.random.split(key, 4)
    if params.layout_seed is not None:
        k_layout = jax.random.PRNGKey(params.layout_seed)
    k_place, k_move = jax.random.split(k_layout)
    xy, box_base, ok = sample_layout(k_place, params)
    # Exactly n_moving obstacles, chosen uniformly, move along the scenario's axis.
    order = jax.random.permutation(k_move, params.n_obstacles)
    moving = jnp.zeros(params.n_obstacles, bool).at[order[: params.n_moving]].set(True)
    moving = moving & (xy[:, 0] > _PARK / 2)  # a parked obstacle stays parked
    speed = jnp.where(moving, params.obstacle_speed * params.move_sign, 0.0)
    vel = jnp.zeros((params.n_obstacles, 2)).at[:, params.move_axis].set(speed)
    pos = params.start_lo + jax.random.uniform(k_start, (3,)) * (params.start_hi - params.start_lo)
    goal = params.goal_lo + jax.random.uniform(k_goal, (3,)) * (params.goal_hi - params.goal_lo)
    yaw = jax.random.uniform(k_yaw, (), minval=-jnp.pi, maxval=jnp.pi)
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


def observe(state: EnvState, params: EnvParams) -> tuple[Array, Array]:
    """The 36-value normalised state of eq. 20 and the raw LIDAR distances (14,) in metres.

    Layout: ``[ξ_1..ξ_14, d_1..d_14, Δx, Δy, Δz, v_x, v_y, v_z, β, d_0]`` where ``ξ`` are hit
    flags (eq. 17), ``d_i / range`` (eq. 31), ``Δ = (target − position) / extent`` (eq. 27),
    ``v / v_max`` (eq. 28), ``β / π`` (eq. 29) and ``d_0 / diagonal`` (eq. 30). With
    ``obs_frame="body"`` Δ and v are expressed along (right, forward, up).
    """
    dist = lidar.cast(state, params)
    hit = (dist < params.lidar_range).astype(jnp.float32)
    rel = state.goal - state.pos
    d0 = jnp.linalg.norm(rel)
    extent = params.world  # k_max − k_min per axis, eq. 27
    obs = jnp.concatenate(
        [
            hit,
            dist / params.lidar_range,
            _to_frame(rel, state.yaw, params.obs_frame) / extent,
            _to_frame(state.vel, state.yaw, params.obs_frame) / params.max_speed,
            (goal_angle(state) / jnp.pi)[None],
            (d0 / jnp.linalg.norm(params.world))[None],
        ]
    )
    return obs.astype(jnp.float32), dist


def observation_bounds(params: EnvParams) -> tuple[np.ndarray, np.ndarray]:
    """Tight ``(low, high)`` of the observation vector, for ``gymnasium.spaces.Box``."""
    rel_xy = np.sqrt(2.0) if params.obs_frame == "body" else 1.0  # a rotated vector can be longer
    low = np.concatenate([np.zeros(28), [-rel_xy, -rel_xy, -1.0, -1.0, -1.0, -1.0, 0.0, 0.0]])
    high = np.concatenate([np.ones(28), [rel_xy, rel_xy, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]])
    return low.astype(np.float32), high.astype(np.float32)


# ---------------------------------------------------------------------------------------
# Step
# ---------------------------------------------------------------------------------------
def _move_obstacles(xy: Array, vel: Array, dt: Array, params: EnvParams):
    """Advance obstacles by ``dt``, reflecting off the world boundary along the motion axis.

    Returns ``(xy_new, vel_new, s, xy_bounce)``: ``s ∈ (0, 1]`` is the fraction of the substep
    at which an obstacle touched the boundary (1 when it did not), ``xy_bounce`` its position
    then. Motion is piecewise linear, so the swept test splits the substep at ``s``.
    """
    ax = params.move_axis
    ext = obstacle_extent(params)[:, ax]
    lo, hi = ext, params.world[ax] - ext
    x, v = xy[:, ax], vel[:, ax]
    x_free = x + v * dt
    below, above = x_free < lo, x_free > hi
    wall = jnp.where(below, lo, hi)
    bounced = below | above
    travel = jnp.where(v == 0, 1.0, v * dt)
    s = jnp.where(bounced, jnp.clip((wall - x) / travel, 0.0, 1.0), 1.0)
    x_new = jnp.where(bounced, 2 * wall - x_free, x_free)
    v_new = jnp.where(bounced, -v, v)
    return (
        xy.at[:, ax].set(x_new),
        vel.at[:, ax].set(v_new),
        s,
        xy.at[:, ax].set(jnp.where(bounced, wall, x_free)),
    )


def _segment_hits(q0: Array, q1: Array, box_base: Array, params: EnvParams) -> Array:
    """Entry fraction (N,) of the relative segment ``q0 → q1`` into each obstacle centred at 0.

    ``q`` are UAV positions relative to the obstacle centre in the horizontal plane (each
    ``(N, 3)``); obstacles are inflated by the UAV radius.
    """
    r = params.uav_radius
    nc = params.n_cylinders
    d = q1 - q0
    c_in, c_out = geometry.cylinder_interval(
        q0[:nc], d[:nc], 0.0, params.cyl_radius + r, -r, params.cyl_height + r
    )
    lo = jnp.concatenate([-params.box_half[:, :2] - r, (box_base - r)[:, None]], axis=1)
    hi = jnp.concatenate(
        [params.box_half[:, :2] + r, (box_base + 2 * params.box_half[:, 2] + r)[:, None]], axis=1
    )
    b_in, b_out = geometry.box_interval(q0[nc:], d[nc:], lo, hi)
    return jnp.concatenate(
        [geometry.segment_entry(c_in, c_out), geometry.segment_entry(b_in, b_out)]
    )


def _relative(p: Array, xy: Array) -> Array:
    """UAV position relative to every obstacle's horizontal centre: (N, 3)."""
    return p[None, :] - jnp.concatenate([xy, jnp.zeros((xy.shape[0], 1))], axis=1)


def _collision_time(p0, p1, xy0, xy1, s, xy_b, box_base, params: EnvParams) -> Array:
    """Earliest fraction of the substep at which the UAV touches any obstacle (inf if none)."""
    if params.n_obstacles == 0:
        return jnp.asarray(jnp.inf)
    q0 = _relative(p0, xy0)
    if params.n_moving == 0:
        return jnp.min(_segment_hits(q0, _relative(p1, xy0), box_base, params))
    # Two linear pieces, split where an obstacle bounced off the boundary (s = 1: no bounce).
    p_s = p0[None] + s[:, None] * (p1 - p0)[None]
    q_s = p_s - jnp.concatenate([xy_b, jnp.zeros((xy_b.shape[0], 1))], axis=1)
    q1 = _relative(p1, xy1)
    u1 = _segment_hits(q0, q_s, box_base, params)
    u2 = _segment_hits(q_s, q1, box_base, params)
    return jnp.minimum(jnp.min(u1 * s), jnp.min(s + u2 * (1 - s)))


def _exit_time(p0: Array, p1: Array, params: EnvParams) -> Array:
    """Fraction at which the segment leaves the world box and flight band (inf if it stays)."""
    lo = jnp.stack([0.0, 0.0, params.band[0]])
    hi = jnp.stack([params.world[0], params.world[1], params.band[1]])
    t_in, t_out = geometry.box_interval(p0, p1 - p0, lo, hi)
    inside0 = jnp.all((p0 >= lo) & (p0 <= hi))
    return jnp.where(~inside0, 0.0, jnp.where(t_out < 1.0, jnp.maximum(t_out, 0.0), jnp.inf))


def step(
    key: Array, state: EnvState, action: Array, params: EnvParams
) -> tuple[Array, EnvState, Array, Array, Array, dict[str, Any]]:
    """Advance one control period.

    ``action = (a_forward, a_right, a_up, a_rotation)`` (eq. 21) is clipped to [−1, 1].
    The period is integrated in ``substeps`` semi-implicit Euler steps whose straight
    segments are each swept against every obstacle (moving ones in their own frame), the goal
    sphere and the world box; the first event ends the episode at the point where it
    happened.

    Returns ``(obs, state, reward, terminated, truncated, info)``; ``info`` holds the
    outcome flags ``success``, ``collision``, ``out_of_bounds``, ``timeout`` (mutually
    exclusive), the reward terms, the distance to the goal, the nearest obstacle surface
    (``clearance``) and the distance flown (``travelled``).
    """
    del key  # the dynamics are deterministic; kept for the gymnax signature
    a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
    n_sub = params.substeps
    dt = params.control_dt / n_sub
    yaw_rate = -params.yaw_gain * a[3] / params.control_dt  # α ← α − 2·a_rotation per step
    thrust = params.force_scale * a[:3]  # (forward, right, up), eq. 21

    pos, vel, yaw = state.pos, state.vel, state.yaw
    xy, ovel = state.obstacle_xy, state.obstacle_vel
    d_before = jnp.linalg.norm(state.goal - pos)
    alive = jnp.asarray(True)
    outcome = jnp.asarray(-1)  # 0 collision, 1 out of bounds, 2 success
    travelled = jnp.asarray(0.0)
    for _ in range(n_sub):
        yaw_new = yaw + yaw_rate * dt
        fwd, right = heading(yaw_new)
        force = jnp.concatenate([thrust[0] * fwd + thrust[1] * right, thrust[2:3]])
        v_new = vel + (force - params.drag * vel) / params.mass * dt
        speed = jnp.linalg.norm(v_new)
        v_new = v_new * jnp.minimum(1.0, params.max_speed / jnp.maximum(speed, 1e-12))
        p_new = pos + v_new * dt
        xy_new, ovel_new, s, xy_b = _move_obstacles(xy, ovel, dt, params)
        times = jnp.stack(
            [
                _collision_time(pos, p_new, xy, xy_new, s, xy_b, state.box_base, params),
                _exit_time(pos, p_new, params),
                geometry.sphere_entry(pos, p_new, state.goal, params.goal_radius),
            ]
        )
        first = jnp.argmin(times)
        t_event = times[first]
        event = alive & (t_event <= 1.0)
        t_move = jnp.where(event, t_event, 1.0)
        p_end = pos + t_move * (p_new - pos)
        travelled = travelled + jnp.where(alive, jnp.linalg.norm(p_end - pos), 0.0)
        pos = jnp.where(alive, p_end, pos)
        vel = jnp.where(alive, jnp.where(event, 0.0 * v_new, v_new), vel)
        yaw = jnp.where(alive, yaw_new, yaw)
        outcome = jnp.where(event, first, outcome)
        alive = alive & ~event
        xy, ovel = xy_new, ovel_new

    time = state.time + 1
    new_state = dataclasses.replace(
        state, pos=pos, vel=vel, yaw=yaw, obstacle_xy=xy, obstacle_vel=ovel, time=time
    )
    obs, dist = observe(new_state, params)
    collision, out_of_bounds, success = outcome == 0, outcome == 1, outcome == 2
    terminated = collision | out_of_bounds | success
    truncated = (time >= params.max_steps) & ~terminated
    d_after = jnp.linalg.norm(new_state.goal - pos)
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
    d_cyl = geometry.point_cylinder_distance(
        state.pos, xy[:nc], params.cyl_radius, 0.0, params.cyl_height
    )
    lo, hi = geometry.box_bounds(xy[nc:], params.box_half, state.box_base)
    d_box = geometry.point_box_distance(state.pos, lo, hi)
    return jnp.min(jnp.concatenate([d_cyl, d_box, jnp.full((1,), jnp.inf)]))


def autoreset_step(key: Array, state: EnvState, action: Array, params: EnvParams):
    """:func:`step`, then a fresh :func:`reset` where the episode ended (same-step autoreset).

    The returned obs/state are the reset ones for finished episodes; the true last
    observation is ``info["final_obs"]`` (needed to bootstrap truncated episodes).
    """
    k_step, k_reset = jax.random.split(key)
    obs, next_state, reward, terminated, truncated, info = step(k_step, state, action, params)
    done = terminated | truncated
    obs_reset, state_reset = reset(k_reset, params)
    pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731
    out_state = jax.tree.map(pick, state_reset, next_state)
    info = dict(info, final_obs=obs)
    return pick(obs_reset, obs), out_state, reward, terminated, truncated, info
