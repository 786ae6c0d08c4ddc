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

from uavpath.validate import ConfigError

REWARD_PRESETS = ("paper", "progress")
OBS_FRAMES = ("body", "world")

Box3 = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class EnvConfig:
    """Everything about the world that is not the obstacle set (see :class:`Scenario`).

    Units are metres, seconds, kilograms and radians. Forces are body-frame:
    ``force_scale · (a_forward, a_right, a_up)`` (eq. 21, Fig. 6), gravity compensated.
    """

    # World (section V-A): 400 × 400 × 100, flight band 20–100.
    world_size: tuple[float, float, float] = (400.0, 400.0, 100.0)
    flight_band: tuple[float, float] = (20.0, 100.0)
    # Start ("blue") and goal ("green") regions in opposite corners; goal sphere of diameter 20.
    start_region: Box3 = ((10.0, 50.0), (10.0, 50.0), (30.0, 70.0))
    goal_region: Box3 = ((350.0, 390.0), (350.0, 390.0), (30.0, 70.0))
    goal_radius: float = 10.0
    # Obstacles keep this far (horizontally) from both regions and from each other.
    region_margin: float = 10.0
    obstacle_gap: float = 5.0
    # UAV: point mass with yaw, linear drag; top speed 20 (section V-A).
    uav_radius: float = 0.5
    mass: float = 15.0
    drag: float = 15.0
    force_scale: tuple[float, float, float] = (300.0, 300.0, 100.0)
    yaw_gain: float = 2.0
    max_speed: float = 20.0
    control_dt: float = 0.5
    substeps: int = 5
    max_steps: int = 1000
    # LIDAR: 14 rays (7 horizontal, 7 vertical, 30° apart, forward ray shared).
    lidar_range: float = 50.0
    lidar_sees_ground: bool = True
    # Reward: "progress" (default, chosen by measurement: docs/results/reward_default.md) or
    # "paper" (eq. 22–26), and their coefficients.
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
            value = getattr(self, f.name)
            for x in _flatten(value):
                if isinstance(x, float) and not math.isfinite(x):
                    fail(f.name, f"must be finite, got {value!r}")
        wx, wy, wz = self.world_size
        if min(self.world_size) <= 0:
            fail("world_size", f"all sizes must be > 0, got {self.world_size}")
        lo, hi = self.flight_band
        if not 0 <= lo < hi <= wz:
            fail("flight_band", f"need 0 <= low < high <= world height {wz}, got {self.flight_band}")
        for name in ("start_region", "goal_region"):
            region = getattr(self, name)
            limits = ((0.0, wx), (0.0, wy), (lo, hi))
            for axis, ((a, b), (amin, amax)) in enumerate(zip(region, limits, strict=True)):
                if not amin <= a <= b <= amax:
                    fail(name, f"axis {'xyz'[axis]} range {(a, b)} must lie in {(amin, amax)}")
        positive = (
            "goal_radius", "mass", "drag", "max_speed", "control_dt", "lidar_range", "d_safe",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                fail(name, f"must be > 0, got {getattr(self, name)}")
        nonneg = (
            "region_margin", "obstacle_gap", "uav_radius", "yaw_gain", "step_penalty",
            "safety_scale", "collision_penalty", "success_bonus", "distance_scale",
            "progress_scale",
        )
        for name in nonneg:
            if getattr(self, name) < 0:
                fail(name, f"must be >= 0, got {getattr(self, name)}")
        if min(self.force_scale) < 0:
            fail("force_scale", f"must be >= 0, got {self.force_scale}")
        if self.substeps < 1:
            fail("substeps", f"must be >= 1, got {self.substeps}")
        if self.max_steps < 1:
            fail("max_steps", f"must be >= 1, got {self.max_steps}")
        if self.reward not in REWARD_PRESETS:
            fail("reward", f"must be one of {REWARD_PRESETS}, got {self.reward!r}")
        if self.obs_frame not in OBS_FRAMES:
            fail("obs_frame", f"must be one of {OBS_FRAMES}, got {self.obs_frame!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str | None = None) -> EnvConfig:
        """Build from plain data (a TOML table), converting lists to tuples; unknown keys fail."""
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
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"env.{key}", str(exc), source) from None
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(f"env.{exc.field}", exc.message, source) from None

    def replace(self, **changes: Any) -> EnvConfig:
        return dataclasses.replace(self, **changes)


def _flatten(value: Any) -> list[Any]:
    if isinstance(value, tuple):
        return [y for x in value for y in _flatten(x)]
    return [value]


def _coerce_like(default: Any, value: Any) -> Any:
    """Convert TOML ``value`` to the type and nesting of ``default``, or raise TypeError."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise TypeError(f"must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(f"must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"must be a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise TypeError(f"must be a string, got {value!r}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(default):
            raise TypeError(f"must be a list of {len(default)} items, got {value!r}")
        return tuple(_coerce_like(d, v) for d, v in zip(default, value, strict=True))
    raise TypeError(f"unsupported setting type {type(default).__name__}")
