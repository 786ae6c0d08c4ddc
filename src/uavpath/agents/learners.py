"""The learners, in one table: what each one is and what it can do.

Each learner is one module of :mod:`uavpath.agents` (``td3``, ``sac``, ``ppo``, ``ppo_gru``) that
registers a :class:`Learner` here when it is imported, as rejax's ``Algorithm`` table does:
its config class (the table's key), the functions that train it and its capabilities as
plain fields. The rest of the house asks the table (:func:`of`), never the config's class
(``isinstance``), the learner's name or its module (``hasattr``): a new learner is one module
that calls :func:`register` (docs/architecture.md, "Add a learner").

The module a learner registers provides, for its agent state ``agent``:

* ``act(agent, obs, key, explore) -> action``; a ``recurrent`` one
  ``act(agent, hidden, obs, key, explore) -> (hidden', action)`` and ``init_hidden(config, n)``;
* with ``q_value``, ``q_value(agent, obs, action)`` (evaluation's Q-value bias);
* with ``on_policy``, ``batch_error(config, n_envs) -> str | None`` (why ``n_envs`` worlds cannot
  train it); its config has ``num_steps`` and a chunk is whole iterations of it;
* for the off-policy driver (:func:`uavpath.agents.loop.init_offpolicy`), ``init(key, config,
  obs_size, action_size)`` and ``update(agent, batch, weights) -> (agent, metrics, td_abs)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

Config = Any  # the frozen config dataclass of a registered learner


@dataclass(frozen=True)
class Learner:
    """One learner and its capabilities."""

    name: str  # as messages name it ("td3" stands for the TD3 family: ddpg, td3, itd3, ...)
    config: type  # its frozen config dataclass: the table's key
    module: ModuleType  # its functions (see the module docstring)
    init_carry: Callable[..., Any]  # (env, config, seed, n_envs) -> carry: a run's whole state
    train_chunk: Callable[..., Any]  # (env, config, carry, steps, info_keys, teacher) -> (carry, records)
    on_policy: bool = False  # a chunk is whole iterations of config.num_steps; module.batch_error
    recurrent: bool = False  # a hidden state per world: module.init_hidden, act(agent, hidden, obs, ...)
    q_value: bool = False  # module.q_value(agent, obs, action): a critic of actions
    distils: bool = False  # config.distill_steps: learns a DAgger teacher's actions first
    teaches: bool = False  # a run of it (trained with obs_obstacles) can be a DAgger teacher
    privileged_critic: bool = False  # its critic reads the env's critic_obstacles rows
    normalises_obs: bool = False  # agent.obs_stats: running observation statistics
    actor_heads: int = 1  # the actor's last layer, in action sizes: 1 (a mean), 2 (SAC's mean, log std)
    ships: bool = True  # a run of it can be shipped as the package's --policy best
    presets: dict[str, Any] = field(default_factory=dict)  # `--algo NAME` → a config of it (PRESETS)


_TABLE: dict[type, Learner] = {}
PRESETS: dict[str, Config] = {}  # every registered learner's presets (uavpath.agents.PRESETS is this dict)


def register(learner: Learner) -> Learner:
    """Add ``learner`` to the table (its module calls this when imported); returns it. A second
    learner for the same config class is a ``ValueError``."""
    known = _TABLE.get(learner.config)
    if known is not None and known != learner:
        raise ValueError(f"{learner.config.__name__} is {known.name}'s config already")
    for name, config in learner.presets.items():
        if not isinstance(config, learner.config):
            raise ValueError(f"preset {name!r} of {learner.name} is not a {learner.config.__name__}")
        if name in PRESETS and type(PRESETS[name]) is not learner.config:
            raise ValueError(f"preset {name!r} is {of(PRESETS[name]).name}'s already")
    _TABLE[learner.config] = learner
    PRESETS.update(learner.presets)
    return learner


def of(config: Config) -> Learner:
    """The learner whose config ``config`` is (by its exact class); a ``TypeError`` naming the
    registered ones for anything else."""
    learner = _TABLE.get(type(config))
    if learner is None:
        known = ", ".join(f"{c.__name__} ({entry.name})" for c, entry in _TABLE.items())
        raise TypeError(f"not a learner's config: {type(config).__name__} (registered: {known})")
    return learner


def registered() -> list[Learner]:
    """Every learner in the table, in the order of registration."""
    return list(_TABLE.values())
