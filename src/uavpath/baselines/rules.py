"""The rule policies: what a learner must beat with nothing learned.

Both read only the 36-value observation (layout in :func:`uavpath.world.env.observe`) and are
jittable JAX, batched over leading axes (``obs (..., 36) -> action (..., 4)``), so they run
inside the same jitted rollout as a learner's actor:

* :class:`Goal` turns toward the goal and flies at it, avoiding nothing;
* :class:`Reactive` steers along the free corridor of the 7 horizontal LIDAR rays that is
  closest to the goal (a vector-field-histogram-style sector choice), with the constants of
  :data:`REACTIVE` tuned on training worlds only.

``make(name, params)`` builds one by name (:data:`JITTABLE`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.world import lidar
from uavpath.world.observation import BETA, DIST, GOAL, HIT, VEL
from uavpath.world.params import Array, EnvParams

__all__ = ["JITTABLE", "REACTIVE", "Goal", "Reactive", "make"]

JITTABLE = ("goal", "reactive")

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
