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

from uavpath import geometry, lidar, rng
from uavpath.scenario import DIRECTIONS, Scenario, get

Array = jax.Array
OBS_SIZE = 36
ACTION_SIZE = 4
_PARK = -1.0e4  # where an obstacle that could not be placed is put: far outside the world
# Placement tries per obstacle. Of 100k E4 layouts (check_placeable with trials=20000,
# seeds 0-4), 1 fails with 32 tries and 0.57% with the first 16.
_CANDIDATES = 32
# Finished episodes reset with the first 16 tries of every obstacle's sequence, which is the
# same layout whenever all obstacles place within them; the rest are redone with all 32.
# Halves a reset's placement work.
_FIRST_TRY = 16
# Batches larger than this step in blocks of it, so that a block's intermediates stay in
# cache (compare N=1024 and N=8192 in benchmarks/env_throughput.py).
_STEP_BLOCK = 1024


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


def sample_layout(key: Array, params: EnvParams, tries: int = _CANDIDATES) -> tuple[Array, Array, Array]:
    """Place every obstacle uniformly at random without overlap, sequentially.

    Each obstacle tries ``_CANDIDATES`` uniform positions inside the world and takes the
    first that keeps ``obstacle_gap`` from every obstacle already placed and
    ``region_margin`` from the start and goal regions. Box base heights are uniform in
    ``[band_low, world_height − height]`` ("positioned in mid-air"). With ``tries`` below
    ``_CANDIDATES`` only the first ``tries`` of each sequence are looked at: the same layout
    when ``ok``, since the candidates are the same numbers.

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
    k_xy, k_z = rng.split(key)

    # Everything that does not depend on the obstacles already placed is computed up front,
    # for all obstacles at once; the sequential loop is left with the pairwise gaps only,
    # since a reset is latency-bound. The draws come from uavpath.rng: jax.random's numbers
    # without the loop XLA:CPU runs its hash in, which had cost half of a reset.
    index = (jnp.arange(n)[:, None, None] * _CANDIDATES + jnp.arange(tries)[:, None]) * 2 + jnp.arange(2)
    u = rng.unit_float(rng.bits_at(k_xy, index.astype(jnp.uint32)))  # rng.uniform(k_xy, (n·32·2,))[index]
    lo, hi = extent, params.world[:2] - extent  # (N, 2)
    cands = lo[:, None] + u * (hi - lo)[:, None]  # (N, K, 2)
    gap_zone = geometry.footprint_gap(
        cands[:, :, None], half[:, None, None], radius[:, None, None], zones_c, zones_h, 0.0
    )  # (N, K, 2)
    zone_free = jnp.all(gap_zone >= params.region_margin, axis=-1)  # (N, K)

    # Obstacle i checks only the i placed before it (static slices: an unrolled loop).
    xy = jnp.zeros((0, 2), jnp.float32)
    oks = [jnp.ones((), bool)]
    for i in range(n):
        gap_obs = geometry.footprint_gap(
            cands[i, :, None], half[i], radius[i], xy[None], half[None, :i], radius[None, :i]
        )  # (K, i)
        free = jnp.all(gap_obs >= params.obstacle_gap, axis=1) & zone_free[i]
        first = jnp.argmax(free)
        oks.append(free[first])
        # An obstacle without a free candidate is parked far outside, where it conflicts with none.
        xy = jnp.concatenate([xy, jnp.where(free[first], cands[i, first], _PARK)[None]])
    box_h = 2 * params.box_half[:, 2]
    base_lo = jnp.broadcast_to(params.band[0], box_h.shape)
    base_hi = params.world[2] - box_h
    box_base = base_lo + rng.uniform(k_z, box_h.shape) * (base_hi - base_lo)
    return xy, box_base, jnp.all(jnp.stack(oks))


def check_placeable(params: EnvParams, trials: int = 256, seed: int = 0, tries: int = _CANDIDATES) -> float:
    """Fraction of ``trials`` sampled layouts in which every obstacle found a place within
    ``tries`` candidates (see :func:`sample_layout`)."""
    keys = jax.random.split(jax.random.PRNGKey(seed), trials)
    oks = jax.jit(jax.vmap(lambda k: sample_layout(k, params, tries)[2]))(keys)
    return float(np.mean(np.asarray(oks)))


# ---------------------------------------------------------------------------------------
# Reset
# ---------------------------------------------------------------------------------------
def reset(key: Array, params: EnvParams) -> tuple[Array, EnvState]:
    """Sample a layout, start, goal and heading; return ``(obs (36,), state)``."""
    return _reset(key, params, _CANDIDATES)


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
    moving = moving & (xy[:, 0] > _PARK / 2)  # a parked obstacle stays parked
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
def obstacle_track(xy: Array, vel: Array, times: Array, params: EnvParams):
    """Closed-form obstacle positions ``times`` seconds ahead, bouncing off the world boundary.

    Motion along ``move_axis`` between the footprint-touching walls ``lo`` and ``lo + L`` is
    free motion on a circle of length 2L folded in half, so no bounce is ever missed or
    accumulates error. Works in the unfolded coordinate ``w``, which grows at ``|v|``.

    Args:
      xy, vel: (N, 2) current positions and velocities.
      times: (T,) non-negative offsets in seconds.

    Returns:
      ``(xy (T, N, 2), vel (T, N, 2), w (T, N), length L (N,))``.
    """
    ax = params.move_axis
    ext = obstacle_extent(params)[:, ax]
    lo, hi = ext, params.world[ax] - ext
    length = jnp.maximum(hi - lo, 1e-6)
    x, v = xy[:, ax], vel[:, ax]
    forward = v >= 0
    w = jnp.where(forward, x - lo, hi - x) + jnp.abs(v) * times[:, None]
    u = jnp.mod(w, 2 * length)
    fold = length - jnp.abs(u - length)  # distance from the start wall, in [0, L]
    x_t = jnp.where(v == 0, x, jnp.where(forward, lo + fold, hi - fold))  # exact when still
    v_t = jnp.where(u < length, v, -v)
    xy_t = jnp.broadcast_to(xy, (times.shape[0],) + xy.shape).at[..., ax].set(x_t)
    vel_t = jnp.broadcast_to(vel, (times.shape[0],) + vel.shape).at[..., ax].set(v_t)
    return xy_t, vel_t, w, length


def _entry_kernel(
    ox,
    oy,
    oz,
    dx,
    dy,
    dz,
    cx,
    cy,
    scale,
    offset,
    box_base,
    cyl_radius,
    cyl_height,
    box_half,
    uav_radius,
    batched=False,
):
    """:func:`_first_entry` written to broadcast over trailing batch axes (see
    :func:`uavpath.geometry.batch_last`). Shapes, with ``M`` either 1 (shared by every
    obstacle) or ``N``: ``ox … dz (K, M, *B)``, ``cx, cy (K', N, *B)``, ``scale, offset
    (K, M, *B)``, ``box_base (Nb, *B)``, ``cyl_radius, cyl_height (Nc, *B)``, ``box_half
    (Nb, 3, *B)``, ``uav_radius (*B)`` → ``(K, *B)``.

    The slab method and the disc quadratic of :mod:`uavpath.geometry`, with the reciprocals
    of the direction computed once per segment, not a division per segment–obstacle pair.
    Where every obstacle shares the segments, a batch
    scans over obstacles with a running minimum; otherwise the obstacles are an axis, then
    a min.
    """
    nc = cyl_radius.shape[0]
    r = uav_radius[None]

    shared = ox.shape[1] == 1  # one segment per substep for every obstacle (none moves)
    # Everything about a segment that does not depend on the obstacle, computed once.
    inv = geometry.reciprocal
    per_pair = (
        ox,
        oy,
        oz,
        dx,
        dy,
        inv(dx),
        inv(dy),
        inv(dz),
        *geometry.disc_terms(dx, dy),
        scale,
        offset,
    )

    def entry(t_in, t_out, scale, offset):
        u = geometry.segment_entry(t_in, t_out)
        return jnp.where(u < jnp.inf, offset + scale * u, jnp.inf)  # not inf · 0 = NaN

    def cyl(ox, oy, oz, dx, dy, inv_dx, inv_dy, inv_dz, a, inv_a, level, scale, offset, cx, cy, rad, h):
        del inv_dx, inv_dy
        r_in, r_out = geometry.disc_interval(ox - cx, oy - cy, dx, dy, rad + r, (a, inv_a, level))
        z_in, z_out = geometry.slab(oz, inv_dz, -r, h + r)
        return entry(jnp.maximum(r_in, z_in), jnp.minimum(r_out, z_out), scale, offset)

    def box(
        ox, oy, oz, dx, dy, inv_dx, inv_dy, inv_dz, a, inv_a, level, scale, offset, cx, cy, base, hx, hy, hz
    ):
        del dx, dy, a, inv_a, level
        x_in, x_out = geometry.slab(ox, inv_dx, cx - hx - r, cx + hx + r)
        y_in, y_out = geometry.slab(oy, inv_dy, cy - hy - r, cy + hy + r)
        z_in, z_out = geometry.slab(oz, inv_dz, base - r, base + 2 * hz + r)
        t_in = jnp.maximum(jnp.maximum(x_in, y_in), z_in)
        t_out = jnp.minimum(jnp.minimum(x_out, y_out), z_out)
        return entry(t_in, t_out, scale, offset)

    cyl_obs = (cx[:, :nc], cy[:, :nc], cyl_radius[None], cyl_height[None])
    box_obs = (cx[:, nc:], cy[:, nc:], box_base[None], *(box_half[None, :, i] for i in range(3)))
    k_shape = jnp.broadcast_shapes(*(v.shape[:1] + v.shape[2:] for v in per_pair + (cx,)))
    best = jnp.full(k_shape, jnp.inf)
    for fn, obs, lo, n in ((cyl, cyl_obs, 0, nc), (box, box_obs, nc, box_base.shape[0])):
        if n == 0:
            continue
        if batched and shared:
            # A scan over obstacles: the segments are derived once, outside the loop, whose
            # body is one fused loop over substeps × environments.
            def body(acc, x, fn=fn):
                return jnp.minimum(acc, fn(*(v[:, 0] for v in per_pair), *x)), None

            best, _ = jax.lax.scan(body, best, tuple(jnp.moveaxis(v, 1, 0) for v in obs))
        else:  # obstacles as axis 1 of every pair (measured faster with a segment per pair)
            pair = per_pair if shared else [v[:, lo : lo + n] for v in per_pair]
            best = jnp.minimum(best, jnp.min(fn(*pair, *obs), axis=1))
    return best


_entry_batched = geometry.batch_last(_entry_kernel)


def _first_entry(o, d, center, scale, offset, box_base, params: EnvParams) -> Array:
    """Earliest entry (K,) of K straight relative segments into any obstacle.

    Segment k starts at ``o[k]`` and moves by ``d[k]`` relative to the obstacles, whose
    horizontal centres are ``center[k]`` (all obstacles are inflated by the UAV radius);
    an entry at fraction ``u`` of segment k counts as ``offset[k] + scale[k] · u``.
    ``o`` and ``d`` are sequences of their x, y, z coordinate arrays, each (K, M); ``center``
    of its x, y ones, each (K or 1, N); ``scale, offset`` are (K, M). ``M = 1`` when every
    obstacle shares a segment, ``M = N`` otherwise. ``inf`` where none is hit.

    Coordinates come as separate arrays, not a trailing axis of 3, to keep every array that
    XLA materialises for one environment at most 512 bytes: beyond that, XLA:CPU runs the
    step's kernels concurrently on its thread pool, and a single environment's step then
    costs about 3x more (measured by ``benchmarks/env_throughput.py --envs 1`` on E8).
    """
    return _entry_batched(
        *o,
        *d,
        *center,
        scale,
        offset,
        box_base,
        params.cyl_radius,
        params.cyl_height,
        params.box_half,
        jnp.asarray(params.uav_radius, jnp.float32),
    )


def _collision_times(p: Array, state: EnvState, times: Array, params: EnvParams):
    """Earliest entry fraction of each substep segment into any obstacle.

    Args:
      p: (K + 1, 3) UAV positions at the substep boundaries ``times`` (K + 1,).

    Returns:
      ``(t (K,), xy (N, 2), vel (N, 2))``: entry fractions (inf for none) and the obstacles'
      positions and velocities at the end of the control period.
    """
    n_sub = params.substeps
    p0, p1 = p[:-1, :, None], p[1:, :, None]  # (K, 3, 1)
    if params.n_moving == 0:  # one segment per substep, shared by every obstacle
        one = jnp.ones((n_sub, 1))
        t = _first_entry(
            [p0[:, i] for i in range(3)],
            [p1[:, i] - p0[:, i] for i in range(3)],
            [state.obstacle_xy[None, :, i] for i in range(2)],
            one,
            jnp.zeros_like(one),
            state.box_base,
            params,
        )
        return t, state.obstacle_xy, state.obstacle_vel
    xy_t, vel_t, w, length = obstacle_track(state.obstacle_xy, state.obstacle_vel, times, params)
    # A bounce inside substep k splits the relative motion into two straight pieces at s.
    n0, n1 = jnp.floor(w[:-1] / length), jnp.floor(w[1:] / length)
    bounced = n1 > n0
    span = jnp.where(bounced, w[1:] - w[:-1], 1.0)
    s = jnp.where(bounced, (n1 * length - w[:-1]) / span, 1.0)  # (K, N)
    ax = params.move_axis
    ext = obstacle_extent(params)[:, ax]
    wall = jnp.where(jnp.mod(n1, 2) == 1, params.world[ax] - ext, ext)
    forward = state.obstacle_vel[:, ax] >= 0
    wall = jnp.where(forward, wall, params.world[ax] - wall)
    # Per coordinate, (K, N) each (see _first_entry): obstacle centres at the substep start,
    # at the bounce and at the end; the UAV at the start and at the bounce.
    c0 = [xy_t[:-1, :, i] for i in range(2)]
    c1 = [xy_t[1:, :, i] for i in range(2)]
    cb = [jnp.where(bounced, wall, c1[i]) if i == ax else c1[i] for i in range(2)]
    u0 = [jnp.broadcast_to(p0[:, i], s.shape) for i in range(3)]
    us = [p0[:, i] + s * (p1[:, i] - p0[:, i]) for i in range(3)]
    # Relative displacement of each piece: the UAV's minus the obstacle's (none in z).
    d1 = [us[i] - p0[:, i] - (cb[i] - c0[i] if i < 2 else 0.0) for i in range(3)]
    d2 = [p1[:, i] - us[i] - (c1[i] - cb[i] if i < 2 else 0.0) for i in range(3)]
    t = jnp.minimum(
        _first_entry(u0, d1, c0, s, jnp.zeros_like(s), state.box_base, params),
        _first_entry(us, d2, cb, 1 - s, s, state.box_base, params),
    )
    return t, xy_t[-1], vel_t[-1]


def _exit_times(p0: Array, p1: Array, params: EnvParams) -> Array:
    """Fraction (K,) at which each segment leaves the world box and flight band (inf if never)."""
    lo = jnp.stack([0.0, 0.0, params.band[0]])
    hi = jnp.stack([params.world[0], params.world[1], params.band[1]])
    _, t_out = geometry.box_interval(p0, p1 - p0, lo, hi)
    inside0 = jnp.all((p0 >= lo) & (p0 <= hi), axis=-1)
    return jnp.where(~inside0, 0.0, jnp.where(t_out < 1.0, jnp.maximum(t_out, 0.0), jnp.inf))


def _integrate(state: EnvState, a: Array, params: EnvParams) -> tuple[Array, Array, Array]:
    """Semi-implicit Euler over the control period: positions (K + 1, 3), velocities (K, 3)
    and headings (K,) of the K substeps. Force = body-frame thrust rotated by the heading,
    minus linear drag; the speed is clipped to ``max_speed`` after each substep."""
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
    v = state.vel
    vels = []
    for k in range(n_sub):  # sequential because of the speed clip
        v = v + (force[k] - params.drag * v) / params.mass * dt
        v = v * jnp.minimum(1.0, params.max_speed / jnp.maximum(jnp.linalg.norm(v), 1e-12))
        vels.append(v)
    vels = jnp.stack(vels)
    pos = jnp.concatenate([state.pos[None], state.pos + jnp.cumsum(vels * dt, axis=0)])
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
    (``clearance``) and the distance flown (``travelled``).
    """
    del key  # the dynamics are deterministic; kept for the gymnax signature
    a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
    n_sub = params.substeps
    pos, vels, yaws = _integrate(state, a, params)
    times = params.control_dt * jnp.arange(n_sub + 1) / n_sub
    t_coll, xy, ovel = _collision_times(pos, state, times, params)
    events = jnp.stack(
        [
            t_coll,
            _exit_times(pos[:-1], pos[1:], params),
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
        xy_event, vel_event, _, _ = obstacle_track(state.obstacle_xy, state.obstacle_vel, t_event[None], params)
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
