"""The oracle: A* around inflated obstacles (in space-time when they move), then tracking.

:func:`plan` and :func:`track` are numpy and per episode: the planner reads the whole state
(every obstacle, its motion, the goal), plans with A* on a grid of the horizontal plane around
inflated obstacles (in space-time when obstacles move), and the controller follows the plan
through the same dynamics with a feedforward PD law. Its success rate estimates what is
possible at all in a world. Given which obstacles it knows (``plan(..., known=)``) and a state
later in the episode, the same planner plans from there around those alone: the ``seen``
baseline (:mod:`uavpath.baselines.seen`) knows only what its LIDAR has hit.
"""

from __future__ import annotations

import heapq
import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from uavpath.world.collision import obstacle_track
from uavpath.world.layout import PARK
from uavpath.world.params import EnvParams, EnvState

__all__ = ["CELL", "CRUISE", "HORIZON", "MARGIN", "MAX_EXPANSIONS", "Plan", "plan", "track"]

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


def _astar(obstacles: _Obstacles, shape: tuple[int, ...], start: tuple[int, ...],
           goal: tuple[int, ...]) -> list[tuple[int, ...]] | None:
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
    def h(c: tuple[int, ...]) -> float:  # the octile distance: exact on an empty 8-neighbour grid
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
