"""World, UAV, sensor and reward constants of the environment, as one validated dataclass.

Defaults follow section V-A of the paper where it gives a number and ``docs/environment.md``
where we had to choose one; every field can be overridden from Python
(``EnvConfig(lidar_range=80.0)``) or from the ``[env]`` table of a scenario TOML file.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from uavpath.validate import ConfigError, check_bool, check_int, check_number, check_table, short_repr

REWARD_PRESETS = ("paper", "progress")
OBS_FRAMES = ("body", "world")
BAND_EXITS = ("end", "clamp")
CYLINDER_SIZES = ("radius", "diameter")

Box3 = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]

# Substeps are unrolled in the jitted step: `uavpath render` of 20 steps took 12 s with 20,
# 22 s with 50 and 136 s with 100 substeps on our 2-core machine; collisions are swept, so
# more substeps only refine the integration of the drag.
MAX_SUBSTEPS = 50
MAX_EPISODE_STEPS = 100_000
# The physical range of every float field (and of each number in a tuple field):
# name -> (low, high, open_low). Units beside the fields of EnvConfig.
MAX_OBS_OBSTACLES = 32
RANGES: dict[str, tuple[float, float, bool]] = {
    "world_size": (10.0, 10_000.0, False),
    "flight_band": (0.0, 10_000.0, False),
    "start_region": (0.0, 10_000.0, False),
    "goal_region": (0.0, 10_000.0, False),
    "goal_radius": (0.1, 1000.0, False),
    "region_margin": (0.0, 1000.0, False),
    "obstacle_gap": (0.0, 1000.0, False),
    "uav_radius": (0.0, 10.0, False),
    "mass": (0.01, 10_000.0, False),
    "drag": (0.0, 10_000.0, True),
    "force_scale": (0.0, 1e6, False),
    "yaw_gain": (0.0, 100.0, False),
    "max_speed": (0.0, 200.0, True),
    "control_dt": (0.01, 10.0, False),
    "lidar_range": (0.1, 10_000.0, False),
    "d_safe": (0.0, 1000.0, True),
    **{name: (0.0, 1000.0, False) for name in (
        "step_penalty", "safety_scale", "collision_penalty", "success_bonus", "distance_scale",
        "progress_scale",
    )},
}


@dataclass(frozen=True)
class EnvConfig:
    """Everything about the world that is not the obstacle set (see :class:`Scenario`).

    Units are metres, seconds, kilograms and radians. Forces are body-frame:
    ``force_scale · (a_forward, a_right, a_up)`` (eq. 21, Fig. 6), gravity compensated.
    Every number has a physical range, :data:`RANGES` (given in ``[...]`` beside each field
    below), and :meth:`validate` refuses anything outside it.
    """

    # World (section V-A): 400 × 400 × 100, flight band 20–100.
    world_size: tuple[float, float, float] = (400.0, 400.0, 100.0)  # m, each [10, 10 000]
    flight_band: tuple[float, float] = (20.0, 100.0)  # m, 0 <= low < high <= world height
    # Leaving the band: "end" the episode as out of bounds (section V-C as we read it) or
    # "clamp" the altitude at the band's edge and fly on (the strict reading of V-C's three
    # end conditions: goal, collision, time). Leaving the world's sides always ends it.
    band_exit: str = "end"
    # Start ("blue") and goal ("green") regions in opposite corners; goal sphere of diameter 20.
    # Both lie in the world and the band, and no start is within goal_radius of a goal.
    start_region: Box3 = ((10.0, 50.0), (10.0, 50.0), (30.0, 70.0))
    goal_region: Box3 = ((350.0, 390.0), (350.0, 390.0), (30.0, 70.0))
    goal_radius: float = 10.0  # m, [0.1, 1000]
    # Obstacles keep this far (horizontally) from both regions and from each other.
    region_margin: float = 10.0  # m, [0, 1000]
    obstacle_gap: float = 5.0  # m, [0, 1000]
    # UAV: point mass with yaw, linear drag; top speed 20 (section V-A).
    uav_radius: float = 0.5  # m, [0, 10]
    # What a scenario's cylinder "radius" number is: "radius" (we read the paper's "15 × 100"
    # as radius 15) or "diameter" (the other reading: radius 7.5).
    cylinder_size: str = "radius"
    mass: float = 15.0  # kg, [0.01, 10 000]
    drag: float = 15.0  # kg/s (N per m/s), (0, 10 000]
    force_scale: tuple[float, float, float] = (300.0, 300.0, 100.0)  # N, each [0, 1e6]
    yaw_gain: float = 2.0  # rad per unit of a_rotation and step, [0, 100]
    max_speed: float = 20.0  # m/s, (0, 200]
    control_dt: float = 0.5  # s per agent step, [0.01, 10]
    substeps: int = 5  # integration and collision substeps per agent step, [1, 50]
    max_steps: int = 1000  # agent steps per episode before the time limit, [1, 100 000]
    # LIDAR: 14 rays (7 horizontal, 7 vertical, 30° apart, forward ray shared).
    lidar_range: float = 50.0  # m, [0.1, 10 000]
    lidar_sees_ground: bool = True
    # Append each ray's change over the last control period (14 values, observation 36 -> 50),
    # so that a memoryless policy can see obstacles move (what two LIDAR frames give).
    lidar_rate: bool = False
    # Append the UAV's offset from the world's centre (3 values, after the rates): where the
    # flight band and the walls are, which the paper's state (eq. 20) does not say.
    obs_position: bool = False
    # Append the K nearest obstacles as the world knows them (6 values each, last): not a
    # sensor but privileged state, to measure what perfect perception would give. [0, 32]
    obs_obstacles: int = 0
    # Hand the same rows of the K nearest obstacles to ppo's value function only (an asymmetric
    # critic, training only): the step's info["privileged"], not part of the observation, so
    # the actor and its export never see them. [0, 32]
    critic_obstacles: int = 0
    # Reward: "progress" (default, chosen by measurement: research/reward_default.md) or
    # "paper" (eq. 22–26), and their coefficients (each [0, 1000], d_safe in m (0, 1000]).
    reward: str = "progress"
    d_safe: float = 10.0
    step_penalty: float = 0.01
    safety_scale: float = 0.1
    collision_penalty: float = 5.0
    success_bonus: float = 5.0
    distance_scale: float = 0.1
    progress_scale: float = 0.1
    # Frame of the relative goal position and velocity in the observation.
    obs_frame: str = "body"

    def __post_init__(self) -> None:
        self.validate()

    def validate(self, source: str | None = None) -> None:
        """Raise :class:`ConfigError` naming the first invalid field."""

        def fail(field: str, message: str) -> None:
            raise ConfigError(field, message, source)

        for f in dataclasses.fields(self):
            try:
                _coerce_like(f.default, getattr(self, f.name))
            except (TypeError, ValueError, OverflowError) as exc:
                fail(f.name, str(exc))
        try:
            for name, (low, high, open_low) in RANGES.items():
                value = getattr(self, name)
                for x in _flatten(value):
                    check_number(x, name, low, high, open_low=open_low)
            check_int(self.substeps, "substeps", 1, MAX_SUBSTEPS)
            check_int(self.max_steps, "max_steps", 1, MAX_EPISODE_STEPS)
            check_bool(self.lidar_sees_ground, "lidar_sees_ground")
            check_bool(self.lidar_rate, "lidar_rate")
            check_bool(self.obs_position, "obs_position")
            check_int(self.obs_obstacles, "obs_obstacles", 0, MAX_OBS_OBSTACLES)
            check_int(self.critic_obstacles, "critic_obstacles", 0, MAX_OBS_OBSTACLES)
        except ConfigError as exc:
            value = getattr(self, exc.field)
            fail(exc.field, exc.message if not isinstance(value, tuple) else f"{exc.message} (in {value})")
        wx, wy, wz = self.world_size
        lo, hi = self.flight_band
        if not 0 <= lo < hi <= wz:
            fail("flight_band", f"need 0 <= low < high <= world height {wz}, got {self.flight_band}")
        for name in ("start_region", "goal_region"):
            region = getattr(self, name)
            limits = ((0.0, wx), (0.0, wy), (lo, hi))
            for axis, ((a, b), (amin, amax)) in enumerate(zip(region, limits, strict=True)):
                if not amin <= a <= b <= amax:
                    fail(name, f"axis {'xyz'[axis]} range {(a, b)} must lie in {(amin, amax)}")
        gap = _box_distance(self.start_region, self.goal_region)
        if gap <= self.goal_radius:
            fail(
                "goal_region",
                f"comes within {gap:g} m of start_region, inside goal_radius {self.goal_radius:g} m: "
                "an episode could start at its goal; move the regions apart",
            )
        if 2 * self.uav_radius >= hi - lo:
            fail("uav_radius", f"{self.uav_radius} m does not fit in the flight band {self.flight_band}")
        if self.reward not in REWARD_PRESETS:
            fail("reward", f"must be one of {REWARD_PRESETS}, got {self.reward!r}")
        if self.obs_frame not in OBS_FRAMES:
            fail("obs_frame", f"must be one of {OBS_FRAMES}, got {self.obs_frame!r}")
        if self.band_exit not in BAND_EXITS:
            fail("band_exit", f"must be one of {BAND_EXITS}, got {self.band_exit!r}")
        if self.cylinder_size not in CYLINDER_SIZES:
            fail("cylinder_size", f"must be one of {CYLINDER_SIZES}, got {self.cylinder_size!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str | None = None) -> EnvConfig:
        """Build from plain data (a TOML table), converting lists to tuples; unknown keys fail."""
        check_table(data, "env", source)
        known = {f.name: f for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key not in known:
                raise ConfigError(
                    f"env.{key}", f"unknown key (known: {', '.join(sorted(known))})", source
                )
            default = known[key].default
            try:
                kwargs[key] = _coerce_like(default, value)
            except (TypeError, ValueError, OverflowError) as exc:
                raise ConfigError(f"env.{key}", str(exc), source) from None
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(f"env.{exc.field}", exc.message, source) from None

    def replace(self, **changes: Any) -> EnvConfig:
        return dataclasses.replace(self, **changes)


def _box_distance(a: Box3, b: Box3) -> float:
    """The shortest distance between a point of box ``a`` and a point of box ``b`` (0 if they meet)."""
    return math.sqrt(sum(max(0.0, a0 - b1, b0 - a1) ** 2 for (a0, a1), (b0, b1) in zip(a, b, strict=True)))


def _flatten(value: Any) -> list[Any]:
    if isinstance(value, tuple):
        return [y for x in value for y in _flatten(x)]
    return [value]


def _coerce_like(default: Any, value: Any) -> Any:
    """Convert TOML ``value`` to the type and nesting of ``default``, or raise TypeError."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise TypeError(f"must be true or false, got {short_repr(value)}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(f"must be an integer, got {short_repr(value)}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"must be a number, got {short_repr(value)}")
        try:
            return float(value)
        except OverflowError:
            raise TypeError(f"must be a finite number, got {short_repr(value)}") from None
    if isinstance(default, str):
        if not isinstance(value, str):
            raise TypeError(f"must be a string, got {short_repr(value)}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(default):
            raise TypeError(f"must be a list of {len(default)} items, got {short_repr(value)}")
        return tuple(_coerce_like(d, v) for d, v in zip(default, value, strict=True))
    raise TypeError(f"unsupported setting type {type(default).__name__}")
