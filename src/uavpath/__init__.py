"""uavpath: deep-RL path planning of a UAV in 3-D worlds with static and moving obstacles.

``import uavpath`` registers the Gymnasium environments ``uavpath/E0-v0`` … ``uavpath/E8-v0``
(E0 has no obstacles). The functional, jittable core lives in :mod:`uavpath.world.env`;
:func:`train` trains one run as ``uavpath train`` does and returns its folder;
:func:`load_policy` gives a trained policy (a run folder's, or the shipped agent's) to fly.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium

from uavpath.validate import ConfigError
from uavpath.world.config import EnvConfig
from uavpath.world.scenario import PRESETS, Scenario

if TYPE_CHECKING:
    from uavpath.experiments.config import RunConfig
    from uavpath.experiments.policy import Policy

__version__ = "0.2.0.dev0"
__all__ = ["ConfigError", "EnvConfig", "PRESETS", "Scenario", "__version__", "load_policy", "train"]


def train(recipe: str | Path | RunConfig | None = None, *, out: str | Path | None = None,
          resume: str | Path | None = None, **overrides: Any) -> Path:
    """Train one run, as ``uavpath train`` does, and return its run folder.

    ``recipe`` is a preset's name (``uavpath presets``: ``"itd3"``, ``"ppo-dagger"``, ...), a
    TOML file with ``[run]``, ``[agent]`` and ``[env]`` tables, a
    :class:`~uavpath.experiments.config.RunConfig`, or ``None`` (``itd3`` on E1 for 2000
    episodes). ``overrides`` are :class:`~uavpath.experiments.config.RunConfig` fields and win
    over the recipe's, as the command's options do (``seed=1``, ``scenario="E8"``,
    ``n_envs=256``, ``agent={...}`` and ``env={...}`` replace those tables); ``steps=N`` trains N
    env steps instead of the recipe's episodes and ``episodes=N`` the other way round.
    ``out`` is the new run folder (default ``runs/<algo>-<scenario>-<time>``); ``resume``
    continues a run folder from its checkpoint instead (then no recipe, and only the budget,
    ``checkpoint_every``, ``snapshot_every``, ``teacher`` and ``progress`` may change).

    Every problem the user can fix (a bad field, a run folder that is not one, a budget a resume
    would shrink, too little memory) raises a :class:`~uavpath.validate.UserError` naming it,
    before any training; a loss that turns non-finite raises
    :class:`~uavpath.experiments.train.TrainingDiverged` with the last good checkpoint kept.
    See :mod:`uavpath.experiments.train`.
    """
    from uavpath.experiments import config, presets  # here: importing uavpath must stay light
    from uavpath.experiments import train as training

    known = {f.name for f in dataclasses.fields(config.RunConfig)}
    for key in overrides:
        if key not in known:
            raise ConfigError(key, f"unknown field of RunConfig (known: {', '.join(sorted(known))})")
    if "steps" in overrides and "episodes" not in overrides:
        overrides["episodes"] = None  # a budget of steps is the whole budget, as `--steps`
    elif "episodes" in overrides and "steps" not in overrides:
        overrides["steps"] = None
    preset = None
    if resume is not None:
        if recipe is not None or out is not None:
            raise ConfigError("resume", "a resumed run keeps its own config and folder: give no recipe "
                              "or out")
        cfg = config.RunConfig(**{**config.manifest_config(resume).to_dict(), **overrides})
    elif isinstance(recipe, config.RunConfig):
        cfg = dataclasses.replace(recipe, **overrides)
    elif recipe is None:
        cfg = config.RunConfig(**overrides)
    elif not isinstance(recipe, str | Path):
        raise ConfigError("recipe", f"must be a preset name, a TOML file or a RunConfig, got "
                          f"{type(recipe).__name__}")
    elif Path(recipe).suffix == ".toml" or Path(recipe).exists():
        cfg = config.RunConfig.from_toml(recipe, **overrides)
    else:
        preset = str(recipe)
        cfg = config.RunConfig.from_toml(presets.path(preset), **overrides)
    return training.run(cfg, out=out, resume=resume, command=["uavpath.train", repr(recipe)], preset=preset)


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
