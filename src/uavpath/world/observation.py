"""The observation's layout: which value of the vector is what, for every option that changes it.

The one source of the observation's slices: :func:`uavpath.world.env.observe` writes the parts
in :meth:`ObsLayout.parts` order, the baselines (:mod:`uavpath.baselines`) read the paper's part
through the constants below, training sizes its networks and buffers with
:attr:`ObsLayout.size` before any environment exists, and the ONNX export describes the input
with :meth:`ObsLayout.describe`.

The paper's state (eq. 20), 36 values, always comes first::

    [ξ_1..ξ_14, d_1..d_14, Δx, Δy, Δz, v_x, v_y, v_z, β, d_0]

``ξ`` the hit flags (eq. 17), ``d_i / range`` (eq. 31), ``Δ = (goal − position) / extent``
(eq. 27), ``v / v_max`` (eq. 28), ``β / π`` (eq. 29), ``d_0 / diagonal`` (eq. 30); then, each
only with its option: 14 LIDAR rates (``lidar_rate``), 3 position values (``obs_position``) and
6 values per privileged obstacle (``obs_obstacles``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

N_RAYS = 14
HIT = slice(0, 14)  # ξ_1..ξ_14: 1 if ray i hits within range
DIST = slice(14, 28)  # d_1..d_14 / lidar_range; d_1..d_7 the horizontal fan (right to left)
GOAL = slice(28, 31)  # Δ (eq. 27)
VEL = slice(31, 34)  # v / v_max (eq. 28)
BETA = 34  # β / π (eq. 29)
D0 = 35  # d_0 / world diagonal (eq. 30)
PAPER_SIZE = 36
POSITION_SIZE = 3
OBSTACLE_FEATURES = 6  # per obstacle: present, nearest-point offset (3), horizontal velocity (2)


@dataclass(frozen=True)
class ObsLayout:
    """Where each part of the observation lies, given the options that change it.

    ``ObsLayout.of(params)`` reads them from :class:`~uavpath.world.params.EnvParams`,
    ``ObsLayout.from_env(table)`` from an ``[env]`` table (a plain dict, defaults for what it
    lacks).
    """

    lidar_rate: bool = False
    obs_position: bool = False
    obs_obstacles: int = 0

    @classmethod
    def of(cls, params: Any) -> ObsLayout:
        return cls(bool(params.lidar_rate), bool(params.obs_position), int(params.obs_obstacles))

    @classmethod
    def from_env(cls, env: dict[str, Any]) -> ObsLayout:
        return cls(bool(env.get("lidar_rate", False)), bool(env.get("obs_position", False)),
                   int(env.get("obs_obstacles", 0)))

    def parts(self) -> list[tuple[str, slice]]:
        """``(name, slice)`` of each part, in order: ``hit``, ``dist``, ``goal``, ``vel``,
        ``beta``, ``d0``, then ``rate``, ``position`` and ``obstacles`` where present."""
        out = [("hit", HIT), ("dist", DIST), ("goal", GOAL), ("vel", VEL),
               ("beta", slice(BETA, BETA + 1)), ("d0", slice(D0, D0 + 1))]
        start = PAPER_SIZE
        for name, n in (("rate", N_RAYS * self.lidar_rate), ("position", POSITION_SIZE * self.obs_position),
                        ("obstacles", OBSTACLE_FEATURES * self.obs_obstacles)):
            if n:
                out.append((name, slice(start, start + n)))
                start += n
        return out

    @property
    def size(self) -> int:
        """The observation's length."""
        return self.parts()[-1][1].stop

    def part(self, name: str) -> slice | None:
        """The slice of part ``name`` (:meth:`parts`), ``None`` where its option is off."""
        return dict(self.parts()).get(name)

    def describe(self, obs_frame: str) -> list[dict[str, Any]]:
        """Every part as ``{"index": [start, stop], "what": ...}``, for the export's manifest."""
        axes = "(right, forward, up)" if obs_frame == "body" else "(x, y, z)"
        what = {
            "hit": "LIDAR hit flags xi_1..xi_14: 1 if ray i hits within range, else 0",
            "dist": "LIDAR distances d_1..d_14 / lidar_range, in [0, 1]",
            "goal": f"goal minus position / world size, along {axes}",
            "vel": f"velocity / max_speed, along {axes}",
            "beta": "beta / pi: horizontal angle between heading and goal, in [0, 1]",
            "d0": "distance to the goal / world diagonal, in [0, 1]",
            "rate": "LIDAR change over the last control period, (d_i - d_i before) / lidar_range, in [-1, 1]",
            "position": f"position minus the world's centre / half the world size, along {axes}",
            "obstacles": f"the {self.obs_obstacles} nearest obstacles (privileged, not sensed), 6 each: "
                         "present (0/1), offset to the nearest surface point / world size and horizontal "
                         f"velocity / max_speed, along {axes}",
        }
        return [{"index": [s.start, s.stop], "what": what[name]} for name, s in self.parts()]
