"""uavpath: deep-RL path planning of a UAV in 3-D worlds with static and moving obstacles.

``import uavpath`` registers the Gymnasium environments ``uavpath/E0-v0`` … ``uavpath/E8-v0``.
The functional, jittable core lives in :mod:`uavpath.env`.
"""

from uavpath.config import ConfigError, EnvConfig
from uavpath.scenario import PRESETS, Scenario

__version__ = "0.1.0"
__all__ = ["ConfigError", "EnvConfig", "PRESETS", "Scenario", "__version__"]
