"""The safety layer: any policy, handed over to the reactive rule when contact is near.

:class:`Shielded` wraps a baseline or a learned actor: it hands control to
:class:`~uavpath.baselines.rules.Reactive` while the LIDAR shows contact ahead along the
current flight direction within :data:`SHIELD_HORIZON` seconds
(``uavpath evaluate RUN_DIR --shield``). Build it with :func:`shield`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from uavpath.baselines.rules import Reactive, make
from uavpath.world.observation import VEL as _VEL
from uavpath.world.params import Array, EnvParams

__all__ = ["SHIELD_HORIZON", "Shielded", "shield"]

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
