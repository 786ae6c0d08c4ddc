"""Off-policy deep-RL learners in JAX: DDPG / TD3 / I-TD3 (one configurable learner) and SAC.

CleanRL-style: each algorithm reads top to bottom in one module (:mod:`~uavpath.agents.td3`,
:mod:`~uavpath.agents.sac`) as pure functions over explicit state pytrees; replay buffers
(:mod:`~uavpath.agents.replay`), plain-JAX networks (:mod:`~uavpath.agents.networks`),
functional environments (:mod:`~uavpath.agents.functional`) and the jitted training driver
(:mod:`~uavpath.agents.loop`) are shared. ``PRESETS`` maps ``ddpg``, ``td3``, ``itd3``,
``td3-per``, ``td3-mean``, ``itd3-rank`` and ``sac`` to their configs.
"""

from uavpath.agents import functional, networks, replay, sac, td3
from uavpath.agents.loop import Carry, init_carry, train, train_chunk
from uavpath.agents.replay import ReplayConfig, Transition
from uavpath.agents.sac import SACConfig
from uavpath.agents.td3 import TD3Config

PRESETS = {**td3.PRESETS, "sac": SACConfig()}

__all__ = [
    "PRESETS",
    "Carry",
    "ReplayConfig",
    "SACConfig",
    "TD3Config",
    "Transition",
    "functional",
    "init_carry",
    "networks",
    "replay",
    "sac",
    "td3",
    "train",
    "train_chunk",
]
