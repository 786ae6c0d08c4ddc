"""uavpath: deep-RL path planning of a UAV in 3-D worlds with static and moving obstacles.

``import uavpath`` registers the Gymnasium environments ``uavpath/E0-v0`` … ``uavpath/E8-v0``
(E0 has no obstacles). The functional, jittable core lives in :mod:`uavpath.world.env`.
"""

import gymnasium

from uavpath.validate import ConfigError
from uavpath.world.config import EnvConfig
from uavpath.world.scenario import PRESETS, Scenario

__version__ = "0.2.0.dev0"
__all__ = ["ConfigError", "EnvConfig", "PRESETS", "Scenario", "__version__"]

for _name in PRESETS:
    _id = f"uavpath/{_name}-v0"
    if _id not in gymnasium.registry:
        gymnasium.register(
            id=_id,
            entry_point="uavpath.world.gym_env:UAVPathEnv",
            vector_entry_point="uavpath.world.gym_env:UAVPathVectorEnv",
            kwargs={"scenario": _name},
        )
