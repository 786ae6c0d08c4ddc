"""Deep-RL learners in JAX: DDPG / TD3 / I-TD3 (one configurable learner), SAC and PPO.

CleanRL-style: each algorithm reads top to bottom in one module (:mod:`~uavpath.agents.td3`,
:mod:`~uavpath.agents.sac`) as pure functions over explicit state pytrees; replay buffers
(:mod:`~uavpath.agents.replay`), plain-JAX networks (:mod:`~uavpath.agents.networks`),
functional environments (:mod:`~uavpath.agents.functional`) and the jitted training driver
(:mod:`~uavpath.agents.loop`) are shared. ``PRESETS`` maps ``ddpg``, ``td3``, ``itd3``,
``td3-per``, ``td3-mean``, ``itd3-rank``, ``sac``, ``ppo`` and ``ppo-gru`` to their configs. The
on-policy :mod:`~uavpath.agents.ppo` and its recurrent variant :mod:`~uavpath.agents.ppo_gru`
bring their own jitted iteration (rollout, GAE, epochs), which the driver's ``init_carry`` and
``train_chunk`` hand a :class:`PPOConfig` (or :class:`PPOGRUConfig`) to.
"""

# isort: off
from uavpath.agents import td3, sac, ppo, ppo_gru  # they register, and list their presets, in this order
# isort: on
from uavpath.agents import functional, learners, networks, replay
from uavpath.agents.loop import Carry, init_carry, train, train_chunk
from uavpath.agents.ppo import PPOConfig
from uavpath.agents.ppo_gru import PPOGRUConfig
from uavpath.agents.replay import ReplayConfig, Transition
from uavpath.agents.sac import SACConfig
from uavpath.agents.td3 import TD3Config

PRESETS = learners.PRESETS  # every registered learner's presets, by name (a new learner's join it)

__all__ = [
    "PRESETS",
    "Carry",
    "PPOConfig",
    "PPOGRUConfig",
    "ReplayConfig",
    "SACConfig",
    "TD3Config",
    "Transition",
    "functional",
    "init_carry",
    "networks",
    "ppo",
    "ppo_gru",
    "replay",
    "sac",
    "td3",
    "train",
    "train_chunk",
]
