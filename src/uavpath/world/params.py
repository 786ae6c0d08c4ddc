"""The parameters and state of the functional core: :class:`EnvParams`, :class:`EnvState`.

Shapes that depend on the scenario (obstacle counts, substeps) are static fields of
:class:`EnvParams`, so each scenario compiles once; every other field is an array leaf and may
be batched.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.world.scenario import DIRECTIONS, Scenario

Array = jax.Array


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
    band_exit: str = _static("end")
    lidar_rate: bool = _static(False)
    obs_position: bool = _static(False)
    obs_obstacles: int = _static(0)
    critic_obstacles: int = _static(0)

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

    @classmethod
    def zeros(cls, params: EnvParams) -> EnvState:
        """A state of zeros (numpy) with the shapes and dtypes that ``reset`` returns for
        ``params``: a template that costs no tracing or compilation."""
        n, nb = params.n_obstacles, params.n_boxes
        f = lambda *shape: np.zeros(shape, np.float32)  # noqa: E731
        return cls(pos=f(3), vel=f(3), yaw=f(), goal=f(3), obstacle_xy=f(n, 2), obstacle_vel=f(n, 2),  # type: ignore[arg-type]  # why: numpy template leaves
                   box_base=f(nb), time=np.zeros((), np.int32), layout_ok=np.zeros((), bool))  # type: ignore[arg-type]  # why: as above


def from_scenario(sc: Scenario) -> EnvParams:
    """The params of a :class:`Scenario` (see :func:`uavpath.world.env.make_params`)."""
    cfg = sc.env
    cyl = [g for g in sc.obstacles if g.kind == "cylinder" for _ in range(g.count)]
    box = [g for g in sc.obstacles if g.kind == "box" for _ in range(g.count)]
    f32 = lambda x: jnp.asarray(x, dtype=jnp.float32)  # noqa: E731
    axis, sign = DIRECTIONS[sc.motion.direction]
    radius_per_size = 0.5 if cfg.cylinder_size == "diameter" else 1.0
    return EnvParams(
        cyl_radius=f32([g.size[0] * radius_per_size for g in cyl]).reshape(-1),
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
        band_exit=cfg.band_exit,
        lidar_rate=cfg.lidar_rate,
        obs_position=cfg.obs_position,
        obs_obstacles=cfg.obs_obstacles,
        critic_obstacles=cfg.critic_obstacles,
    )
