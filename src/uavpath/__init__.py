"""uavpath: deep-RL path planning of a UAV in 3-D worlds with static and moving obstacles.

``import uavpath`` registers the Gymnasium environments ``uavpath/E0-v0`` … ``uavpath/E8-v0``
(E0 has no obstacles). The functional, jittable core lives in :mod:`uavpath.world.env`;
:func:`load_policy` gives a trained policy (a run folder's, or the shipped agent's) to fly.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium

from uavpath.validate import ConfigError
from uavpath.world.config import EnvConfig
from uavpath.world.scenario import PRESETS, Scenario

if TYPE_CHECKING:
    from uavpath.experiments.policy import Policy

__version__ = "0.2.0.dev0"
__all__ = ["ConfigError", "EnvConfig", "PRESETS", "Scenario", "__version__", "load_policy"]


def load_policy(source: str | Path) -> Policy:
    """The greedy policy of a run folder, or of the agent shipped in the package for ``"best"``:
    ``policy.jax`` (jittable, ``obs (..., n) -> action (..., 4)``), ``policy.numpy`` (the same on
    numpy arrays) and ``policy.env`` (the env options its observation needs:
    ``uavpath.world.env.make_params(scenario, **policy.env)``). A source that is not a run
    folder or ``"best"`` raises a :class:`~uavpath.validate.UserError` naming it; an observation
    of the wrong size (or, given to ``numpy`` or ``step``, holding NaN or infinity) a
    ``uavpath.experiments.policy.PolicyError``, a ``ValueError`` naming the size expected
    (``policy.obs_size``). See :mod:`uavpath.experiments.policy`."""
    from uavpath.experiments import policy  # here: importing uavpath must stay light

    return policy.load(source)

for _name in PRESETS:
    _id = f"uavpath/{_name}-v0"
    if _id not in gymnasium.registry:
        gymnasium.register(
            id=_id,
            entry_point="uavpath.world.gym_env:UAVPathEnv",
            vector_entry_point="uavpath.world.gym_env:UAVPathVectorEnv",
            kwargs={"scenario": _name},
        )
