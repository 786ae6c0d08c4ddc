"""Scenarios: which obstacles a world holds and how they move, as plain validated data.

The paper's eight scenarios (section V-B) are :data:`PRESETS` ``E1`` … ``E8``. A user scenario
is a TOML file::

    name = "corridor"
    description = "two rows of pillars"

    [[obstacles]]
    kind = "cylinder"      # vertical, standing on the ground
    count = 6
    radius = 15.0
    height = 100.0

    [[obstacles]]
    kind = "box"           # axis-aligned, floating at a random base height
    count = 4
    size = [30.0, 30.0, 50.0]   # length (x) × width (y) × height (z)

    [motion]               # optional: some obstacles move and bounce off the world boundary
    fraction = 0.5         # share of all obstacles that move, chosen anew each episode
    speed = 10.0           # m/s
    direction = "-y"       # "+x", "-x", "+y" or "-y"

    [env]                  # optional: any EnvConfig field, e.g. a longer LIDAR
    lidar_range = 80.0

Layouts are re-sampled each episode from the scenario's distribution; ``layout_seed`` pins one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NoReturn

from uavpath.validate import ConfigError, check_int, check_number, check_table, short_repr
from uavpath.world.config import EnvConfig

OBSTACLE_KINDS = ("cylinder", "box")
DIRECTIONS = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0)}
MAX_OBSTACLE_SPEED = 40.0
MAX_OBSTACLES = 256
MIN_OBSTACLE_SIZE = 0.1  # m: the least radius, height or box side (a pole; the UAV's radius is 0.5 m)


@dataclass(frozen=True)
class ObstacleGroup:
    """``count`` identical obstacles.

    ``size`` is ``(radius, height)`` for a cylinder and ``(length_x, width_y, height_z)`` for a
    box; the paper writes cylinders as "15×100" (radius × height) and boxes as "30×30×50".
    """

    kind: str
    count: int
    size: tuple[float, ...]


@dataclass(frozen=True)
class Motion:
    """A ``fraction`` of all obstacles moves at ``speed`` along ``direction``, reversing at the
    world boundary (section V-B: "move in the negative direction of the Y-axis")."""

    fraction: float = 0.0
    speed: float = 0.0
    direction: str = "-y"


@dataclass(frozen=True)
class Scenario:
    name: str
    obstacles: tuple[ObstacleGroup, ...]
    motion: Motion = Motion()
    description: str = ""
    env: EnvConfig = field(default_factory=EnvConfig)
    layout_seed: int | None = None

    def __post_init__(self) -> None:
        self.validate()

    # -- derived quantities -------------------------------------------------------------
    @property
    def n_cylinders(self) -> int:
        return sum(g.count for g in self.obstacles if g.kind == "cylinder")

    @property
    def n_boxes(self) -> int:
        return sum(g.count for g in self.obstacles if g.kind == "box")

    @property
    def n_obstacles(self) -> int:
        return self.n_cylinders + self.n_boxes

    @property
    def n_moving(self) -> int:
        return round(self.motion.fraction * self.n_obstacles) if self.motion.speed > 0 else 0

    def with_env(self, **changes: Any) -> Scenario:
        """A copy with some :class:`EnvConfig` fields changed."""
        return dataclasses.replace(self, env=self.env.replace(**changes))

    def pinned(self, layout_seed: int | None) -> Scenario:
        """A copy whose obstacle layout is the same in every episode (``None`` unpins)."""
        return dataclasses.replace(self, layout_seed=layout_seed)

    # -- validation -----------------------------------------------------------------------
    def validate(self, source: str | None = None) -> None:
        def fail(fieldname: str, message: str) -> NoReturn:
            raise ConfigError(fieldname, message, source)

        if not self.name:
            fail("name", "must be a non-empty string")
        for i, g in enumerate(self.obstacles):
            where = f"obstacles[{i}]"
            if g.kind not in OBSTACLE_KINDS:
                fail(f"{where}.kind", f"must be one of {OBSTACLE_KINDS}, got {g.kind!r}")
            if g.count < 0:
                fail(f"{where}.count", f"must be >= 0, got {g.count}")
            want = 2 if g.kind == "cylinder" else 3
            if len(g.size) != want:
                fail(f"{where}.size", f"a {g.kind} needs {want} sizes, got {g.size}")
            names = ("radius", "height") if g.kind == "cylinder" else ("size",) * 3
            for name, s in zip(names, g.size, strict=True):
                if not (math.isfinite(s) and s >= MIN_OBSTACLE_SIZE):
                    fail(f"{where}.{name}", f"must be at least {MIN_OBSTACLE_SIZE} m (a thinner obstacle "
                         f"slips between the LIDAR's rays), got {s}")
            wx, wy, wz = self.env.world_size
            if g.kind == "cylinder":
                r, h = g.size
                if 2 * r >= min(wx, wy):
                    fail(f"{where}.radius", f"{r} does not fit in the world {self.env.world_size}")
                if h > wz:
                    fail(f"{where}.height", f"{h} exceeds the world height {wz}")
            else:
                lx, ly, lz = g.size
                if lx >= wx or ly >= wy:
                    fail(f"{where}.size", f"{g.size} does not fit in the world {self.env.world_size}")
                band_lo, band_hi = self.env.flight_band
                if lz > wz - band_lo:
                    fail(f"{where}.size", f"height {lz} leaves no room above the band floor {band_lo}")
        if self.n_obstacles > MAX_OBSTACLES:
            fail("obstacles", f"at most {MAX_OBSTACLES} obstacles, got {self.n_obstacles}")
        m = self.motion
        if not 0.0 <= m.fraction <= 1.0:
            fail("motion.fraction", f"must be in [0, 1], got {m.fraction}")
        if not 0.0 <= m.speed <= MAX_OBSTACLE_SPEED:
            fail("motion.speed", f"must be in [0, {MAX_OBSTACLE_SPEED}] m/s, got {m.speed}")
        if m.direction not in DIRECTIONS:
            fail("motion.direction", f"must be one of {tuple(DIRECTIONS)}, got {m.direction!r}")
        if self.layout_seed is not None and not 0 <= self.layout_seed < 2**31:
            fail("layout_seed", f"must be in [0, 2**31), got {self.layout_seed}")
        self._check_placeable(fail)

    def _check_placeable(self, fail) -> None:
        """Reject obstacle sets whose footprints cannot fit in the free floor area.

        Random sequential placement jams well below full coverage (about 55 % for discs), so
        anything above half of the free area is refused; :func:`uavpath.world.env.check_placeable`
        then confirms by sampling.
        """
        env = self.env
        wx, wy, _ = env.world_size
        grow = env.obstacle_gap / 2
        area = 0.0
        for g in self.obstacles:
            if g.kind == "cylinder":
                one = math.pi * (g.size[0] + grow) ** 2
            else:
                one = (g.size[0] + 2 * grow) * (g.size[1] + 2 * grow)
            area += g.count * one
        keep_out = 0.0
        for (x0, x1), (y0, y1), _ in (env.start_region, env.goal_region):
            keep_out += (x1 - x0 + 2 * env.region_margin) * (y1 - y0 + 2 * env.region_margin)
        free = wx * wy - keep_out
        if area > 0.5 * free:
            fail(
                "obstacles",
                f"{self.n_obstacles} obstacles cover {area:.0f} m² of the {free:.0f} m² free "
                "floor (more than half): they cannot be placed without overlap",
            )


# The paper's scenarios (section V-B).
_CYL_TALL = ObstacleGroup("cylinder", 5, (15.0, 100.0))
_CYL_SHORT = ObstacleGroup("cylinder", 5, (15.0, 50.0))
_CUBE = ObstacleGroup("box", 5, (30.0, 30.0, 50.0))
_SLAB = ObstacleGroup("box", 5, (50.0, 30.0, 50.0))
_FLAT = ObstacleGroup("box", 5, (50.0, 30.0, 30.0))

PRESETS: dict[str, Scenario] = {
    "E1": Scenario("E1", (_CYL_TALL,), description="5 cylinders 15×100 (static)"),
    "E2": Scenario("E2", (_CYL_TALL, _CUBE), description="5 cylinders 15×100, 5 boxes 30×30×50"),
    "E3": Scenario(
        "E3",
        (_CYL_TALL, _CYL_SHORT, _SLAB),
        description="5 cylinders 15×100, 5 cylinders 15×50, 5 boxes 50×30×50",
    ),
    "E4": Scenario(
        "E4",
        (_CYL_TALL, _CYL_SHORT, _CUBE, _FLAT),
        description="5 cylinders 15×100, 5 cylinders 15×50, 5 boxes 30×30×50, 5 boxes 50×30×30",
    ),
    "E5": Scenario(
        "E5", (_CYL_TALL, _CUBE), Motion(0.5, 10.0, "-y"),
        description="as E2, half of the obstacles moving along −Y at 10 m/s",
    ),
    "E6": Scenario(
        "E6", (_CYL_TALL, _CUBE), Motion(0.5, 20.0, "-y"),
        description="as E2, half of the obstacles moving along −Y at 20 m/s",
    ),
    "E7": Scenario(
        "E7", (_CYL_TALL, _CUBE), Motion(1.0, 10.0, "-y"),
        description="as E2, all obstacles moving along −Y at 10 m/s",
    ),
    "E8": Scenario(
        "E8", (_CYL_TALL, _CUBE), Motion(1.0, 20.0, "-y"),
        description="as E2, all obstacles moving along −Y at 20 m/s",
    ),
}
# A world without obstacles, for smoke tests and learning checks.
PRESETS["E0"] = Scenario("E0", (), description="no obstacles")

# reports a field's problem and raises ConfigError
_Fail = Callable[[str, str], NoReturn]

_TOP_KEYS = {"name", "description", "obstacles", "motion", "env", "layout_seed"}
_CYLINDER_KEYS = {"kind", "count", "radius", "height"}
_BOX_KEYS = {"kind", "count", "size"}
_MOTION_KEYS = {"fraction", "speed", "direction"}


def from_dict(data: dict[str, Any], source: str | None = None, default_name: str = "custom") -> Scenario:
    def fail(fieldname: str, message: str) -> NoReturn:
        raise ConfigError(fieldname, message, source)

    check_table(data, "<file>", source)
    _reject_unknown(data, _TOP_KEYS, "", fail)
    groups = []
    raw_groups = data.get("obstacles", [])
    if not isinstance(raw_groups, list):
        fail("obstacles", "must be an array of tables ([[obstacles]])")
    for i, g in enumerate(raw_groups):
        where = f"obstacles[{i}]"
        if not isinstance(g, dict):
            fail(where, f"must be a table, got {short_repr(g)}")
        kind = g.get("kind")
        if not isinstance(kind, str) or kind not in OBSTACLE_KINDS:
            fail(f"{where}.kind", f"must be one of {OBSTACLE_KINDS}, got {short_repr(kind)}")
        _reject_unknown(g, _CYLINDER_KEYS if kind == "cylinder" else _BOX_KEYS, f"{where}.", fail)
        count = g.get("count", 1)
        if isinstance(count, bool) or not isinstance(count, int):
            fail(f"{where}.count", f"must be an integer, got {short_repr(count)}")
        try:
            check_int(count, f"{where}.count", 0, MAX_OBSTACLES)
        except ConfigError as exc:
            fail(exc.field, exc.message)
        if kind == "cylinder":
            for key in ("radius", "height"):
                if key not in g:
                    fail(f"{where}.{key}", "is required for a cylinder")
            size: tuple[float, ...] = (_number(g["radius"], f"{where}.radius", fail),
                                       _number(g["height"], f"{where}.height", fail))
        else:
            raw = g.get("size")
            if not isinstance(raw, list) or len(raw) != 3:
                fail(f"{where}.size", f"must be [length_x, width_y, height_z], got {short_repr(raw)}")
            size = tuple(_number(s, f"{where}.size", fail) for s in raw)
        groups.append(ObstacleGroup(kind, count, size))
    raw_motion = data.get("motion", {})
    if not isinstance(raw_motion, dict):
        fail("motion", f"must be a table, got {short_repr(raw_motion)}")
    _reject_unknown(raw_motion, _MOTION_KEYS, "motion.", fail)
    motion = Motion(
        fraction=_number(raw_motion.get("fraction", 0.0), "motion.fraction", fail),
        speed=_number(raw_motion.get("speed", 0.0), "motion.speed", fail),
        direction=_string(raw_motion.get("direction", "-y"), "motion.direction", fail),
    )
    raw_env = data.get("env", {})
    if not isinstance(raw_env, dict):
        fail("env", f"must be a table, got {short_repr(raw_env)}")
    env = EnvConfig.from_dict(raw_env, source=source)
    name = _string(data.get("name", default_name), "name", fail)
    description = _string(data.get("description", ""), "description", fail)
    layout_seed = data.get("layout_seed")
    if layout_seed is not None and (isinstance(layout_seed, bool) or not isinstance(layout_seed, int)):
        fail("layout_seed", f"must be an integer, got {short_repr(layout_seed)}")
    try:
        return Scenario(
            name=name, obstacles=tuple(groups), motion=motion,
            description=description, env=env, layout_seed=layout_seed,
        )
    except ConfigError as exc:
        raise ConfigError(exc.field, exc.message, source) from None


def to_dict(scenario: Scenario) -> dict[str, Any]:
    """Plain data that :func:`from_dict` reads back into an equal scenario."""
    groups = []
    for g in scenario.obstacles:
        if g.kind == "cylinder":
            groups.append({"kind": g.kind, "count": g.count, "radius": g.size[0], "height": g.size[1]})
        else:
            groups.append({"kind": g.kind, "count": g.count, "size": list(g.size)})
    default = EnvConfig()
    env = {
        f.name: _listify(getattr(scenario.env, f.name))
        for f in dataclasses.fields(EnvConfig)
        if getattr(scenario.env, f.name) != getattr(default, f.name)
    }
    out: dict[str, Any] = {"name": scenario.name, "description": scenario.description}
    out["obstacles"] = groups
    out["motion"] = dataclasses.asdict(scenario.motion)
    if env:
        out["env"] = env
    if scenario.layout_seed is not None:
        out["layout_seed"] = scenario.layout_seed
    return out


def _listify(value: Any) -> Any:
    return [_listify(v) for v in value] if isinstance(value, tuple) else value


def _number(value: Any, fieldname: str, fail: _Fail) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(fieldname, f"must be a number, got {short_repr(value)}")
    try:
        check_number(value, fieldname)
        return float(value)
    except (ConfigError, OverflowError):
        fail(fieldname, f"must be a finite number, got {short_repr(value)}")


def _string(value: Any, fieldname: str, fail: _Fail) -> str:
    if not isinstance(value, str):
        fail(fieldname, f"must be a string, got {short_repr(value)}")
    return value


def _reject_unknown(table: dict[str, Any], allowed: set[str], prefix: str, fail: _Fail) -> None:
    for key in table:
        if key not in allowed:
            fail(f"{prefix}{key}", f"unknown key (allowed: {', '.join(sorted(allowed))})")
