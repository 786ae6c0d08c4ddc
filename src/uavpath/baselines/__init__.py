"""Baseline policies that learn nothing, and the safety layer: what a learner is measured against.

A room of its own above the world (it reads the world's observation and state) and below the
experiments that fly it (docs/architecture.md).

Two read only the 36-value observation (layout in :func:`uavpath.world.env.observe`) and are
jittable JAX, batched over leading axes (``obs (..., 36) -> action (..., 4)``), so they run
inside the same jitted rollout as a learner's actor:

* :class:`Goal` turns toward the goal and flies at it, avoiding nothing;
* :class:`Reactive` steers along the free corridor of the 7 horizontal LIDAR rays that is
  closest to the goal (a vector-field-histogram-style sector choice), with the constants of
  :data:`REACTIVE` tuned on training worlds only.

The third, the **oracle** (:func:`plan` and :func:`track`), is numpy and per episode: it
reads the whole state (every obstacle, its motion, the goal), plans with A* on a grid of the
horizontal plane around inflated obstacles (in space-time when obstacles move) and follows the
plan through the same dynamics with a feedforward PD controller. Its success rate estimates
what is possible at all in a world. Given which obstacles it knows (``plan(..., known=)``)
and a state later in the episode, the same planner plans from there around those alone: the
``seen`` baseline (:mod:`uavpath.baselines.seen`) knows only what its LIDAR has hit.

``make(name, params)`` builds a jittable policy by name (:data:`JITTABLE`).

:class:`Shielded` is a safety layer for any of them or for a learned actor: it hands control
to :class:`Reactive` while the LIDAR shows contact ahead along the current flight direction
within :data:`SHIELD_HORIZON` seconds (``uavpath evaluate RUN_DIR --shield``).
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.world import lidar
from uavpath.world.collision import obstacle_track
from uavpath.world.layout import PARK
from uavpath.world.observation import BETA, DIST, GOAL, HIT, VEL
from uavpath.world.params import Array, EnvParams, EnvState

__all__ = ["JITTABLE", "NAMES", "REACTIVE", "SHIELD_HORIZON", "Goal", "Plan", "Reactive", "Shielded",
           "make", "plan", "shield", "track"]

JITTABLE = ("goal", "reactive")
NAMES = (*JITTABLE, "oracle", "seen")

# Observation slices (uavpath.world.observation): hit flags ξ_1..ξ_14, distances d_i / range,
# the goal offset Δ (eq. 27), the velocity v / v_max (eq. 28), β / π (eq. 29).
_HIT_H, _DIST_H = slice(HIT.start, HIT.start + 7), slice(DIST.start, DIST.start + 7)  # d_1 (right) … d_7
_DOWN, _UP = DIST.start + 7, DIST.start + 13  # d_8 down, d_14 up; d_10 at −30°, d_12 at +30°
_HIT_SLANT, _DIST_SLANT = HIT.start + np.array([9, 11]), DIST.start + np.array([9, 11])  # d_10, d_12
_GOAL, _VEL, _BETA = GOAL, VEL, BETA
# Bearings of the horizontal rays, positive to the right (the sign of a_rotation that turns
# toward them: α ← α − 2·a_rotation, eq. 21): d_1 at +90° … d_7 at −90°.
_RAY_BEARING = -lidar.ANGLES


def _static(default=dataclasses.MISSING):
    return field(default=default, metadata={"static": True})


def _goal_offset(obs: Array, extent: Array, body: bool) -> tuple[Array, Array, Array]:
    """``(bearing, horizontal distance, height difference)`` of the goal, each (...,).

    The bearing is positive to the right. With ``obs_frame="world"`` the side is unknown, so
    β (eq. 29) is taken as a bearing to the right.
    """
    right, forward, up = jnp.moveaxis(obs[..., _GOAL] * extent, -1, 0)
    bearing = jnp.arctan2(right, forward) if body else obs[..., _BETA] * jnp.pi
    return bearing, jnp.hypot(right, forward), up


def _approach(dist: Array) -> Array:
    """Speed factor near the goal, by horizontal distance (m): slower within 40 m, so as not to
    orbit it, but never under 0.2."""
    return jnp.clip(dist / 40.0, 0.2, 1.0)


def _climb(up: Array) -> Array:
    """Vertical thrust toward the goal's height (``up`` m above): full beyond 10 m."""
    return jnp.clip(up / 10.0, -1.0, 1.0)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Goal:
    """Turn toward the goal, fly forward when facing it (slower when near), match its height.

    Obstacles are ignored: the floor any avoidance must beat. Build with :func:`make`.
    """

    extent: Array  # (3,) world size, the normalisation of the goal offset (eq. 27)
    yaw_gain: Array  # () rad per unit of a_rotation and step (eq. 21)
    body: bool = _static(True)  # obs_frame == "body"

    def __call__(self, obs: Array) -> Array:
        """``obs (..., 36) -> action (..., 4)`` in [−1, 1]."""
        bearing, dist, up = _goal_offset(obs, self.extent, self.body)
        turn = jnp.clip(bearing / self.yaw_gain, -1.0, 1.0)  # one step turns by yaw_gain · turn
        ahead = jnp.maximum(jnp.cos(bearing), 0.0) ** 2 * _approach(dist)
        return jnp.stack([ahead, jnp.zeros_like(ahead), _climb(up), turn], axis=-1)


# The reactive policy's constants, tuned by benchmarks/tune_reactive.py on training worlds
# only (see Reactive).
REACTIVE = {
    "half_width": 8.0,  # m: a return closer than this to a direction's line blocks it
    "reach": 25.0,  # m: a direction free this far (or to the goal) counts as fully free
    "free_weight": 3.0,  # score of a fully free direction, against 1 per π rad off the goal
    "momentum": 0.5,  # score of flying on along the current velocity, at top speed
    "stop": 8.0,  # m: the free reach at which the allowed speed is zero
    "brake": 0.5,  # 1/s: allowed speed per metre of free reach beyond `stop`
    "floor": 8.0,  # m: climb away from anything this close straight below (or above)
}
# Candidate directions of the sector choice: every 15° across the LIDAR's front half.
_CANDIDATES = np.deg2rad(np.arange(-90.0, 91.0, 15.0)).astype(np.float32)
_BETWEEN = (0.25, 0.5, 0.75)  # where points are put between the returns of neighbouring rays


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Reactive:
    """A LIDAR-only rule policy: fly toward the goal along the free direction closest to it.

    Each horizontal ray return is a point ``p_i = d_i·u_i``; where two neighbouring rays both
    hit, three points between them stand for the surface in the 30° gap, and the returns of
    the ±30° rays of the vertical plane count as points straight ahead (a box floating just
    above or below the fan). A direction ``θ`` is blocked from where such a point lies ahead
    within ``half_width`` of its line; its *free reach* ``F(θ)`` is the distance along ``θ``
    to the nearest one (the LIDAR range if none). Among 13 directions at 15° steps across the
    front half and the goal's own bearing ``θ_g`` (clipped to ±90°), the policy takes the
    best score

        s(θ) = free_weight · min(F(θ), n) / n − |θ − θ_g| / π + momentum · |v| / v_max · cos(θ − θ_v)

    with ``n = min(reach, goal distance)`` and ``θ_v`` the bearing of the horizontal velocity
    (a memoryless policy's one memory: it keeps going round an obstacle on the side it
    chose). It turns to face that direction and flies at ``brake · (F(θ) − stop)`` m/s (at
    most ``v_max``), scaled by ``cos²`` of the turn and slowed near the goal as :class:`Goal`
    is; a lateral thrust damps sideslip, so the UAV goes where its LIDAR looks. Height follows
    the goal's, except that anything within ``floor`` straight below (a cylinder top) or
    above pushes away. It cannot see an obstacle's speed, nor anything behind it.

    Tuning (``benchmarks/tune_reactive.py`` reproduces it): coordinate search from
    ``half_width 6, reach 40, free_weight 3, momentum 0.5, stop 8, brake 0.5, floor 8``, each
    constant in turn over a small grid, two sweeps, maximising the mean SR over E1–E8 of 512
    episodes each on the training keys ``scenario_key(0, name)`` (held-out worlds come from
    ``scenario_key(S + EVAL_SEED_OFFSET, name)`` and were never used). It moved
    ``half_width`` 6 → 8 and ``reach`` 40 → 25 (mean SR 68.1 → 71.0 %); the second sweep
    changed nothing. The result is :data:`REACTIVE`.
    """

    extent: Array  # (3,) world size (eq. 27)
    yaw_gain: Array  # () rad per unit of a_rotation (eq. 21)
    lidar_range: Array  # () m (eq. 31)
    max_speed: Array  # () m/s (eq. 28)
    thrust_per_speed: Array  # () drag / forward force: the action that holds a speed of 1 m/s
    half_width: Array
    reach: Array
    free_weight: Array
    momentum: Array
    stop: Array
    brake: Array
    floor: Array

    def returns(self, obs: Array) -> tuple[Array, Array]:
        """The returns as horizontal points ``(right, forward)`` in metres, (..., 27, 2), and
        which are real, (..., 27): the 7 ray ends, then 3 points on the segment between each
        pair of neighbouring rays that both hit (the surface between them, which the 30° gaps
        would otherwise hide: a box corner can lie between two rays), then the returns of the
        ±30° rays of the vertical plane, put straight ahead at their horizontal distance."""
        d = obs[..., _DIST_H] * self.lidar_range  # (..., 7)
        hit = obs[..., _HIT_H] > 0.5
        ends = d[..., None] * jnp.stack([jnp.sin(_RAY_BEARING), jnp.cos(_RAY_BEARING)], axis=-1)
        f = jnp.asarray(_BETWEEN)[:, None, None]  # (3, 1, 1)
        between = (1.0 - f) * ends[..., None, :-1, :] + f * ends[..., None, 1:, :]  # (..., 3, 6, 2)
        pair = jnp.broadcast_to((hit[..., :-1] & hit[..., 1:])[..., None, :], between.shape[:-1])
        flat = between.shape[:-3] + (-1,)
        slant = obs[..., _DIST_SLANT] * self.lidar_range * np.cos(np.pi / 6)
        slant = jnp.stack([jnp.zeros_like(slant), slant], axis=-1)
        points = jnp.concatenate([ends, between.reshape(flat + (2,)), slant], axis=-2)
        real = jnp.concatenate([hit, pair.reshape(flat), obs[..., _HIT_SLANT] > 0.5], axis=-1)
        return points, real

    def free_reach(self, obs: Array, directions: Array) -> Array:
        """``F(θ)`` in metres for ``directions (..., K)`` (bearing, right positive): (..., K)."""
        points, real = self.returns(obs)  # (..., M, 2), (..., M)
        u = jnp.stack([jnp.sin(directions), jnp.cos(directions)], axis=-1)  # (..., K, 2)
        along = jnp.einsum("...md,...kd->...km", points, u)
        px, py = points[..., None, :, 0], points[..., None, :, 1]
        across = jnp.abs(px * u[..., 1, None] - py * u[..., 0, None])
        blocks = real[..., None, :] & (along > 0.0) & (across < self.half_width)
        return jnp.min(jnp.where(blocks, along, self.lidar_range), axis=-1)

    def __call__(self, obs: Array) -> Array:
        """``obs (..., 36) -> action (..., 4)`` in [−1, 1]."""
        bearing, dist, up = _goal_offset(obs, self.extent, True)
        goal_dir = jnp.clip(bearing, -jnp.pi / 2, jnp.pi / 2)
        fan = jnp.broadcast_to(_CANDIDATES, bearing.shape + _CANDIDATES.shape)
        dirs = jnp.concatenate([fan, goal_dir[..., None]], axis=-1)  # (..., K)
        free = self.free_reach(obs, dirs)
        need = jnp.maximum(jnp.minimum(self.reach, dist), 1.0)[..., None]
        vel = obs[..., _VEL] * self.max_speed  # (right, forward, up), body frame
        # Momentum: a direction along the current horizontal velocity scores higher, which keeps
        # the UAV on one side of an obstacle instead of dithering in front of it.
        moving = jnp.hypot(vel[..., 0], vel[..., 1]) / self.max_speed
        along_vel = jnp.cos(dirs - jnp.arctan2(vel[..., 0], vel[..., 1])[..., None])
        score = (self.free_weight * jnp.minimum(free, need) / need
                 - jnp.abs(dirs - bearing[..., None]) / jnp.pi
                 + self.momentum * moving[..., None] * along_vel)
        best = jnp.argmax(score, axis=-1)[..., None]
        heading = jnp.take_along_axis(dirs, best, axis=-1)[..., 0]
        reach = jnp.take_along_axis(free, best, axis=-1)[..., 0]
        # Speed: what the free reach allows, slower while turning and near the goal (as Goal).
        speed = jnp.clip(self.brake * (reach - self.stop), 0.0, self.max_speed)
        speed = speed * jnp.cos(heading) ** 2 * _approach(dist)
        gain = 2.0 * self.thrust_per_speed  # thrust per m/s of speed error: a 1 s correction
        forward = self.thrust_per_speed * speed + gain * (speed - vel[..., 1])
        lateral = -gain * vel[..., 0]
        # Height: the goal's, but away from anything close straight below or above.
        below = obs[..., _DOWN] * self.lidar_range
        above = obs[..., _UP] * self.lidar_range
        climb = _climb(up)
        climb = jnp.where(below < self.floor, jnp.maximum(climb, 1.0 - below / self.floor), climb)
        climb = jnp.where(above < self.floor, jnp.minimum(climb, above / self.floor - 1.0), climb)
        turn = heading / self.yaw_gain
        return jnp.clip(jnp.stack([forward, lateral, climb, turn], axis=-1), -1.0, 1.0)


def make(name: str, params: EnvParams, **constants: float):
    """The jittable policy ``name`` (``goal`` or ``reactive``) for worlds of ``params``.

    ``constants`` override :data:`REACTIVE` (for tuning). Policies are pytrees: jit takes
    them as arguments, and a new value of a constant does not recompile.
    """
    body = params.obs_frame == "body"
    if name == "goal":
        return Goal(params.world, params.yaw_gain, body)
    if name == "reactive":
        if not body:  # its turns and its sideslip damping read the body-frame offset and velocity
            raise ValueError("the reactive policy needs obs_frame='body'")
        unknown = set(constants) - set(REACTIVE)
        if unknown:
            raise ValueError(f"unknown reactive constants: {', '.join(sorted(unknown))}")
        values = {k: jnp.asarray(v, jnp.float32) for k, v in {**REACTIVE, **constants}.items()}
        return Reactive(params.world, params.yaw_gain, params.lidar_range, params.max_speed,
                        params.drag / params.force_scale[0], **values)
    raise ValueError(f"unknown policy {name!r}: use one of {', '.join(JITTABLE)}")



# s: the shield takes over when the free reach along the flight direction is shorter than the
# distance flown in this time plus the reactive policy's stopping distance (3 control steps).
SHIELD_HORIZON = 1.5


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Shielded:
    """A safety layer: ``inner``'s action, unless the LIDAR shows imminent contact, then
    ``fallback``'s (the :class:`Reactive` policy's sector choice, which steers round it).

    Contact is imminent when the UAV moves faster than 1 m/s horizontally and the free reach
    (:meth:`Reactive.free_reach`) along its horizontal velocity is under
    ``speed · horizon + fallback.stop`` metres. It sees what the LIDAR sees (the front half
    and the vertical fan) and nothing of an obstacle's speed; ``inner`` is any pytree
    callable ``obs (..., n) -> action (..., 4)`` (a learned actor, or a baseline).
    """

    inner: Any
    fallback: Reactive
    horizon: Array  # () s

    def takes_over(self, obs: Array) -> Array:
        """Whether the shield acts for ``obs (..., n)``: (...,) bool."""
        vel = obs[..., _VEL] * self.fallback.max_speed  # (right, forward, up), body frame
        speed = jnp.hypot(vel[..., 0], vel[..., 1])
        direction = jnp.arctan2(vel[..., 0], vel[..., 1])
        free = self.fallback.free_reach(obs, direction[..., None])[..., 0]
        return (speed > 1.0) & (free < speed * self.horizon + self.fallback.stop)

    def __call__(self, obs: Array) -> Array:
        return jnp.where(self.takes_over(obs)[..., None], self.fallback(obs), self.inner(obs))


def shield(inner: Any, params: EnvParams, horizon: float = SHIELD_HORIZON) -> Shielded:
    """``inner`` behind the safety layer, for worlds of ``params`` (body-frame observations)."""
    return Shielded(inner, make("reactive", params), jnp.asarray(horizon, jnp.float32))


# ---------------------------------------------------------------------------------------
# The oracle: A* around inflated obstacles (in space-time when they move), then tracking
# ---------------------------------------------------------------------------------------
CELL = 5.0  # m: side of a grid cell of the horizontal plane
# m kept by the planned path from every obstacle's surface and from the world's walls: the
# UAV's radius (0.5) and room for the controller's tracking error (in the 3200 episodes of
# docs/results/baselines.md, no flight with a plan collided).
MARGIN = 3.0
CRUISE = 14.0  # m/s: a static plan is flown at this speed (70 % of the top speed)
HORIZON = 400  # control steps a space-time plan may take (200 s at 0.5 s)
MAX_EXPANSIONS = 400_000  # A* gives up after this many nodes (no plan: the oracle hovers)
_WAIT = 1.0  # cost of waiting one step in a cell, in cells of flight
# (dx, dy, cost in m) of a move to each of the 8 neighbours, and of a wait in place.
_MOVES = [(dx, dy, CELL * math.hypot(dx, dy)) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dx or dy]
_STAY = (0, 0, CELL * _WAIT)
_OMEGA = 1.5  # rad/s: the tracking controller's natural frequency (critically damped; by hand)


class Plan(NamedTuple):
    """A timed path: the UAV should be at ``points[i]`` (m) ``times[i]`` s after the reset,
    straight lines in between, then stay at the last point. ``found`` is False when A*
    found no path (the plan is then the start point: the oracle hovers)."""

    times: np.ndarray  # (W,)
    points: np.ndarray  # (W, 3)
    found: bool


class _Obstacles:
    """The obstacles that matter to a flight between two heights, as numpy, with the
    horizontal clearance of points to them at the times of the environment's substeps (from
    ``state``'s on). Only the ``known`` ones (N,) count (default: every obstacle)."""

    def __init__(self, params: EnvParams, state: EnvState, z_lo: float, z_hi: float, steps: int,
                 known: np.ndarray | None = None):
        nc = params.n_cylinders
        self.dt = float(params.control_dt) / params.substeps  # one substep: a fine time step
        self.sub = params.substeps
        xy0, vel = np.asarray(state.obstacle_xy), np.asarray(state.obstacle_vel)
        known = np.ones(len(xy0), bool) if known is None else np.asarray(known, bool)
        self.moving = bool(np.any(vel[known] != 0.0))
        times = self.dt * np.arange(steps * self.sub + 1) if self.moving else np.zeros(1)
        # The environment's own closed-form motion (bounces included): (T, N, 2).
        track = obstacle_track(state.obstacle_xy, state.obstacle_vel, jnp.asarray(times), params)
        self.xy = np.asarray(track[0])
        base = np.asarray(state.box_base)
        bottom = np.concatenate([np.zeros(nc), base])
        top = np.concatenate([np.asarray(params.cyl_height), base + 2 * np.asarray(params.box_half)[:, 2]])
        placed = xy0[:, 0] > PARK / 2
        self.relevant = known & placed & (bottom < z_hi + MARGIN) & (top > z_lo - MARGIN)
        self.radius = np.concatenate([np.asarray(params.cyl_radius), np.zeros(params.n_boxes)])
        self.half = np.concatenate([np.zeros((nc, 2)), np.asarray(params.box_half)[:, :2]])
        self.world = np.asarray(params.world)[:2]

    def _distance(self, xy: np.ndarray, centres: np.ndarray, half: np.ndarray) -> np.ndarray:
        """Horizontal distance (m) from ``xy (P, 2)`` to the nearest wall or relevant obstacle,
        each a rounded rectangle of ``centres`` and ``half`` extents (P or 1, n, 2) and the
        obstacle's corner radius (a cylinder's radius, a box's 0): (P,)."""
        walls = np.minimum(xy, self.world - xy).min(axis=-1)
        if not self.relevant.any():
            return walls
        gap = np.maximum(np.abs(xy[:, None] - centres) - half, 0.0)
        surface = np.hypot(gap[..., 0], gap[..., 1]) - self.radius[self.relevant]
        return np.minimum(walls, surface.min(axis=-1))

    def clearance(self, xy: np.ndarray, fine: np.ndarray) -> np.ndarray:
        """Horizontal distance (m) from each point ``xy (P, 2)`` at fine time index
        ``fine (P,)`` to the nearest relevant obstacle surface or wall: (P,)."""
        centres = self.xy[np.minimum(fine, len(self.xy) - 1)][:, self.relevant]  # (P, n, 2)
        return self._distance(xy, centres, self.half[self.relevant][None])

    def blocked(self, centres: np.ndarray, step: int) -> np.ndarray:
        """Which grid cells (centres (P, 2)) a straight move to a neighbour may not start or
        end in during control step ``step``: (P,). Each obstacle counts as the region it
        sweeps over the step's substeps (it moves along one axis: a rectangle stretched along
        it, a cylinder becomes a stadium)."""
        need = MARGIN + CELL / np.sqrt(2.0)  # a move passes within CELL/√2 of an end cell's centre
        span = self.xy[step * self.sub : (step + 1) * self.sub + 1] if self.moving else self.xy
        lo, hi = span.min(axis=0)[self.relevant], span.max(axis=0)[self.relevant]  # (n, 2)
        half = self.half[self.relevant] + (hi - lo) / 2
        return self._distance(centres, (lo + hi)[None] / 2, half[None]) < need


def _astar(obstacles: _Obstacles, shape: tuple[int, int], start: tuple[int, int],
           goal: tuple[int, int]) -> list[tuple[int, int, int]] | None:
    """Shortest free path of grid cells from ``start`` to ``goal`` (``(ix, iy)``), as
    ``(step, ix, iy)`` with one move (or, when obstacles move, a wait) per control step;
    ``None`` if there is none within :data:`HORIZON` steps and :data:`MAX_EXPANSIONS`.

    Costs are metres flown (a wait costs :data:`_WAIT` cells); the heuristic is the octile
    distance, admissible, so the path is the shortest one on the grid. With moving obstacles the nodes
    are (step, cell) and the occupancy is that of each step; otherwise the nodes are cells.
    """
    nx, ny = shape
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    centres = (np.stack([ix, iy], -1).reshape(-1, 2) + 0.5) * CELL
    occupancy: dict[int, np.ndarray] = {}

    def free(step: int, cell: tuple[int, int]) -> bool:
        if step not in occupancy:
            occupancy[step] = ~obstacles.blocked(centres, step).reshape(nx, ny)
        return bool(occupancy[step][cell])

    moving = obstacles.moving
    moves = [*_MOVES, _STAY] if moving else _MOVES
    def h(c: tuple[int, int]) -> float:  # the octile distance: exact on an empty 8-neighbour grid
        dx, dy = abs(c[0] - goal[0]), abs(c[1] - goal[1])
        return CELL * (max(dx, dy) + (math.sqrt(2.0) - 1.0) * min(dx, dy))

    first = (0, *start)
    best = {first if moving else start: 0.0}
    parent: dict = {}
    heap = [(h(start), -0.0, first)]  # ties of f go to the deeper node: far fewer expansions
    expanded = 0
    while heap and expanded < MAX_EXPANSIONS:
        _, g, node = heapq.heappop(heap)
        g, (step, cx, cy) = -g, node
        key = node if moving else (cx, cy)
        if g > best[key]:
            continue  # a stale entry
        if (cx, cy) == goal:
            path = [node]
            while path[-1] in parent:
                path.append(parent[path[-1]])
            return path[::-1]
        expanded += 1
        occ_step = step if moving else 0
        if step + 1 > HORIZON or (node != first and not free(occ_step, (cx, cy))):
            continue
        for dx, dy, cost in moves:
            cell = (cx + dx, cy + dy)
            if not (0 <= cell[0] < nx and 0 <= cell[1] < ny) or not free(occ_step, cell):
                continue
            nxt = (step + 1 if moving else 0, *cell)
            g2 = g + cost
            k2 = nxt if moving else cell
            if g2 < best.get(k2, math.inf):
                best[k2] = g2
                parent[nxt] = node
                heapq.heappush(heap, (g2 + h(cell), -g2, nxt))
    return None


def _segment_clear(obstacles: _Obstacles, a: np.ndarray, b: np.ndarray, ta: float, tb: float) -> bool:
    """Whether the straight flight from ``a`` at ``ta`` to ``b`` at ``tb`` (xy, m; s) keeps
    :data:`MARGIN` from every relevant obstacle, checked every metre and every substep."""
    n = int(max(np.ceil(np.linalg.norm(b - a)), np.ceil((tb - ta) / obstacles.dt), 1))
    f = np.linspace(0.0, 1.0, n + 1)
    xy = a + f[:, None] * (b - a)
    fine = np.round((ta + f * (tb - ta)) / obstacles.dt).astype(int)
    if not obstacles.moving:
        fine[:] = 0
    return bool(np.all(obstacles.clearance(xy, fine) >= MARGIN))


def _shortcut(obstacles: _Obstacles, xy: np.ndarray, times: np.ndarray) -> list[int]:
    """Indices of the waypoints kept by string pulling: from each kept waypoint, the farthest
    later one reachable in a straight clear line (at the path's own times)."""
    keep, i = [0], 0
    while i < len(xy) - 1:
        j = i + 1
        while j + 1 < len(xy) and _segment_clear(obstacles, xy[i], xy[j + 1], times[i], times[j + 1]):
            j += 1
        keep.append(j)
        i = j
    return keep


def plan(params: EnvParams, state: EnvState, known: np.ndarray | None = None) -> Plan:
    """The oracle's plan from a reset ``state``: it knows every obstacle and its motion.

    From a later ``state`` the plan starts at its position and time (its ``times`` count from
    the reset, as :func:`track` reads them); with ``known`` (N,) bool it avoids only those
    obstacles, as if the others were not there.

    Flies from the start height to the goal's linearly in time, so only obstacles that
    reach into that height range (plus :data:`MARGIN`) matter; plans on a :data:`CELL`-metre
    grid of the horizontal plane, cells closer than ``MARGIN + CELL/√2`` to an obstacle or
    wall blocked, with :func:`_astar` (in space-time when obstacles move, one cell or a wait
    per control step: 10–14 m/s), then shortens the path by string pulling (:func:`_shortcut`)
    with every straight piece checked against the exact inflated obstacles. A static plan is
    then timed at :data:`CRUISE`; a space-time one keeps its times.
    """
    start, goal = np.asarray(state.pos, np.float64), np.asarray(state.goal, np.float64)
    obstacles = _Obstacles(params, state, min(start[2], goal[2]), max(start[2], goal[2]), HORIZON, known)
    now = float(state.time) * float(params.control_dt)
    shape = tuple(int(n) for n in np.ceil(np.asarray(params.world)[:2] / CELL))
    cell = lambda p: tuple(int(v) for v in np.clip(p[:2] // CELL, 0, np.array(shape) - 1))  # noqa: E731
    path = _astar(obstacles, shape, cell(start), cell(goal))
    if path is None:
        return Plan(np.full(1, now), start[None], False)
    steps = np.array([s for s, _, _ in path], float)
    xy = (np.array([(x, y) for _, x, y in path], float) + 0.5) * CELL
    xy[0], xy[-1] = start[:2], goal[:2]
    dt = float(params.control_dt)
    times = steps * dt if obstacles.moving else np.zeros(len(xy))
    keep = _shortcut(obstacles, xy, times)
    xy, times = xy[keep], times[keep]
    if not obstacles.moving:
        times = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]) / CRUISE
    z = start[2] + (goal[2] - start[2]) * times / max(times[-1], 1e-9)
    return Plan(now + times, np.column_stack([xy, z]), True)


def _reference(p: Plan, t: float) -> np.ndarray:
    """Where the plan is at time ``t`` (s): (3,)."""
    return np.array([np.interp(t, p.times, p.points[:, k]) for k in range(3)])


def track(p: Plan, state: EnvState, params: EnvParams, face: bool = False) -> np.ndarray:
    """The action (4,) that follows plan ``p`` from ``state``: a critically damped PD force on
    the position error plus the drag of the plan's velocity (feedforward), turned into the
    body-frame thrusts of eq. 21 with the heading held (no rotation).

    With ``face``, the heading instead turns toward the plan's horizontal velocity (as far as
    one step's rotation reaches: eq. 21), so that the LIDAR's forward ray looks where the UAV
    flies, and the thrusts are those of the step's mean heading; below 1 m/s it is held."""
    dt = float(params.control_dt)
    t = float(state.time) * dt
    ref = _reference(p, t)
    v_ref = (_reference(p, t + dt) - ref) / dt  # the plan's velocity over the coming step
    pos, vel = np.asarray(state.pos, np.float64), np.asarray(state.vel, np.float64)
    force = float(params.drag) * v_ref + float(params.mass) * (
        _OMEGA**2 * (ref - pos) + 2 * _OMEGA * (v_ref - vel))
    yaw, turn = float(state.yaw), 0.0
    if face and math.hypot(v_ref[0], v_ref[1]) > 1.0:
        off = math.remainder(math.atan2(v_ref[1], v_ref[0]) - yaw, 2 * math.pi)
        turn = float(np.clip(-off / float(params.yaw_gain), -1.0, 1.0))  # α ← α − gain · turn
        # The substeps turn evenly, the k-th of K to −gain·turn·k/K: their mean heading.
        yaw -= float(params.yaw_gain) * turn * (params.substeps + 1) / (2 * params.substeps)
    fwd, right = np.array([np.cos(yaw), np.sin(yaw)]), np.array([np.sin(yaw), -np.cos(yaw)])
    body = np.array([force[:2] @ fwd, force[:2] @ right, force[2]]) / np.asarray(params.force_scale)
    return np.append(np.clip(body, -1.0, 1.0), turn).astype(np.float32)
