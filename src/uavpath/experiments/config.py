"""A run's config and reading a run folder back: what ``uavpath train`` is told, built once.

:class:`RunConfig` is one run's plain data (``[run]``, ``[agent]`` and ``[env]`` tables of a
``--config`` TOML or a preset, ``run.json``'s ``config``), validated when it is made; its
learner config (:meth:`RunConfig.agent_config`) and training environment (:func:`make_env`)
are built from it. :func:`manifest_config` and :func:`load_run` read a run folder back (its
config, its greedy weights) for evaluation, export, shipping and DAgger's teacher, none of
which imports training; the memory a config needs is checked when training starts
(:meth:`RunConfig.check_memory`), so a smaller machine still reads a run.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax

from uavpath.agents import PRESETS, functional, learners, loop
from uavpath.agents.replay import ReplayConfig
from uavpath.experiments import checkpoint, resume_checks, rundir, validation
from uavpath.experiments.memory import memory_estimate
from uavpath.validate import (  # noqa: F401  (MAX_SEED: a run's seed bound, re-exported)
    MAX_SEED,
    ConfigError,
    check_bool,
    check_int,
    check_memory,
    check_table,
    format_bytes,
    read_toml,
    short_repr,
)
from uavpath.world.config import EnvConfig
from uavpath.world.env import make_params, obs_size

MAX_COUNT = 2**31 - 1  # env steps and episodes: the step counters are int32


# ---------------------------------------------------------------------------------------
# The config
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunConfig:
    """What one run trains, on what, for how long. ``agent`` and ``env`` override the
    algorithm preset's and the scenario's defaults field by field.

    Ranges: ``seed`` [0, 2^31 - 1]; ``episodes`` and ``steps`` [1, 2^31 - 1] or ``None``;
    ``n_envs`` [1, 2^16]; ``chunk`` [1, 10^7] vectorised steps; ``checkpoint_every`` [1, 10^6]
    chunks; ``snapshot_every`` [0, 2^31 - 1] episodes; ``validate_every`` [0, 10^6] chunks;
    ``validate_episodes`` [1, 10^5] per training scenario. The replay buffer, networks, batches and
    chunk records together must fit in the memory of the machine that trains
    (:meth:`check_memory`, when training starts).
    """

    algo: str = "itd3"
    scenario: str = "E1"
    seed: int = 0
    episodes: int | None = 2000  # stop after this many finished episodes ...
    steps: int | None = None  # ... or after this many environment steps (whichever comes first)
    n_envs: int = 1
    chunk: int = 1000  # vectorised environment steps per jitted chunk
    checkpoint_every: int = 10  # chunks
    snapshot_every: int = 0  # episodes; 0: none
    # Every K chunks (and at the end) fly the greedy policy on held-out validation worlds and
    # keep the best actor in selected.npz (uavpath.experiments.validation); 0: none.
    validate_every: int = 0
    validate_episodes: int = 200  # per training scenario
    # DAgger's teacher (with agent.distill_steps): a ppo run folder trained with [env]
    # obs_obstacles = K on the same scenarios (uavpath.experiments.teacher); None: none.
    teacher: str | None = None
    progress: bool = True
    agent: dict[str, Any] = field(default_factory=dict)
    env: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.algo, str) or self.algo not in PRESETS:
            raise ConfigError("algo", f"must be one of {', '.join(PRESETS)}, got {short_repr(self.algo)}")
        if not isinstance(self.scenario, str) or not self.scenario:
            raise ConfigError(
                "scenario", f"must be a preset name or a scenario file, got {short_repr(self.scenario)}"
            )
        check_int(self.seed, "seed", 0, MAX_SEED)
        check_int(self.n_envs, "n_envs", 1, 2**16)
        names = self.scenarios
        if not all(names):
            raise ConfigError("scenario", f"has an empty name in its comma-separated list: "
                              f"{short_repr(self.scenario)}")
        if len(names) > 1 and self.n_envs % len(names):
            raise ConfigError("n_envs", f"a mixture of {len(names)} scenarios ({self.scenario}) steps the "
                              f"same number of environments of each: n_envs must be a multiple of "
                              f"{len(names)}, got {self.n_envs}")
        check_int(self.chunk, "chunk", 1, 10**7)
        check_int(self.checkpoint_every, "checkpoint_every", 1, 10**6)
        check_int(self.snapshot_every, "snapshot_every", 0, MAX_COUNT)
        check_int(self.validate_every, "validate_every", 0, 10**6)
        check_int(self.validate_episodes, "validate_episodes", 1, 10**5)
        if self.episodes is None and self.steps is None:
            raise ConfigError("episodes", "set episodes or steps")
        if self.episodes is not None:
            check_int(self.episodes, "episodes", 1, MAX_COUNT)
        if self.steps is not None:
            check_int(self.steps, "steps", 1, MAX_COUNT)
        check_bool(self.progress, "progress")
        check_table(self.agent, "agent")
        check_table(self.env, "env")
        # Built once, here: the learner's config and the env's, from the tables (validated).
        object.__setattr__(self, "_agent", self._build_agent())
        object.__setattr__(self, "_env", EnvConfig.from_dict(self.env))
        agent = self.agent_config()
        self._check_ppo()
        if self.env.get("critic_obstacles") and not learners.of(agent).privileged_critic:
            raise ConfigError("env.critic_obstacles", f"is ppo's asymmetric critic; {self.algo}'s critics "
                              "do not read privileged state: set it to 0 or use --algo ppo")
        if len(set(names)) > 1:
            self._check_mixture()

    def check_memory(self) -> None:
        """A :class:`ConfigError` naming the largest part if training this config would not fit
        in this machine's memory (:func:`memory_estimate`). Checked when training starts or
        resumes, not when a config is read: a run trained on a larger machine is still
        evaluated, exported or shipped here."""
        parts = memory_estimate(self, self.agent_config())
        field = max(parts, key=lambda name: parts[name][1])
        detail = ", ".join(f"{w} {format_bytes(n)}" for w, n in parts.values())
        check_memory(sum(n for _, n in parts.values()), field, f"training ({detail})")

    def _check_ppo(self) -> None:
        """An on-policy learner's chunk is whole iterations of whole minibatches; a teacher
        comes with a distilling learner's distill_steps."""
        agent = self.agent_config()
        learner = learners.of(agent)
        if self.teacher is not None and (not isinstance(self.teacher, str) or not self.teacher):
            raise ConfigError("teacher", f"must be a run folder, got {short_repr(self.teacher)}")
        distill = agent.distill_steps if learner.distils else 0
        if (self.teacher is None) != (distill == 0):
            raise ConfigError("teacher", "a teacher (--teacher RUN_DIR, e.g. a run of `uavpath train "
                              "--preset ppo-teacher`) and agent.distill_steps > 0 (ppo only) go "
                              f"together: got teacher {short_repr(self.teacher)}, distill_steps {distill}")
        if not learner.on_policy:
            return
        if self.chunk % agent.num_steps:
            raise ConfigError("chunk", f"a {learner.name} chunk is whole iterations: it must be a multiple "
                              f"of agent.num_steps = {agent.num_steps}, got {self.chunk}")
        if (why := learner.module.batch_error(agent, self.n_envs)) is not None:
            raise ConfigError("n_envs", why)

    def _check_mixture(self) -> None:
        """The scenarios of a mixture must give observations of one size (one network sees them all)."""
        sizes = {}
        for name in dict.fromkeys(self.scenarios):
            try:
                sizes[name] = obs_size(make_params(name, **self.env))
            except ValueError as exc:  # ConfigError is one too: an unknown or invalid scenario
                # the whole message: it names the scenario's file and key, which the field alone would lose
                raise ConfigError("scenario", f"in the mixture {self.scenario}: {exc}") from None
        if len(set(sizes.values())) > 1:
            detail = ", ".join(f"{name} {size}" for name, size in sizes.items())
            raise ConfigError("scenario", f"a mixture's scenarios must give observations of one size "
                              f"(their [env] tables set different observation options): {detail} values")

    @property
    def scenarios(self) -> list[str]:
        """The training scenarios: one, or a comma-separated mixture (``"E1,E4,E8"``)."""
        return [s.strip() for s in self.scenario.split(",")]

    def agent_config(self) -> loop.Config:
        """The learner's config: the ``algo`` preset with the ``agent`` table's changes (built
        and validated once, when this config was made)."""
        return self._agent  # type: ignore[attr-defined]

    @property
    def env_config(self) -> EnvConfig:
        """The ``env`` table as an :class:`~uavpath.world.config.EnvConfig` (built once)."""
        return self._env  # type: ignore[attr-defined]

    def _build_agent(self) -> loop.Config:
        base = PRESETS[self.algo]
        known = {f.name for f in dataclasses.fields(base)}
        for key in self.agent:
            if key not in known:
                raise ConfigError(f"agent.{key}", f"unknown key (known: {', '.join(sorted(known))})")
        changes = dict(self.agent)
        try:
            if isinstance(changes.get("replay"), dict):
                replay_known = {f.name for f in dataclasses.fields(ReplayConfig)}
                for key in changes["replay"]:
                    if key not in replay_known:
                        raise ConfigError(
                            f"replay.{key}", f"unknown key (known: {', '.join(sorted(replay_known))})"
                        )
                changes["replay"] = dataclasses.replace(base.replay, **changes["replay"])
            return dataclasses.replace(base, **changes)
        except ConfigError as exc:
            raise ConfigError(f"agent.{exc.field}", exc.message) from None
        except TypeError as exc:
            raise ConfigError("agent", str(exc)) from None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, source: str | None = None, **overrides: Any) -> RunConfig:
        """Build from plain data (``run.json``'s config); unknown keys and every invalid value
        are a :class:`ConfigError` naming ``source``; keyword ``overrides`` win."""
        check_table(data, "config", source)
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                raise ConfigError(str(key), f"unknown key (known: {', '.join(sorted(known))})", source)
        try:
            return cls(**{**data, **overrides})
        except ConfigError as exc:
            raise ConfigError(exc.field, exc.message, source) from None

    @classmethod
    def from_toml(cls, path: str | Path, **overrides: Any) -> RunConfig:
        """Read ``[run]``, ``[agent]`` and ``[env]`` tables (and ignore a preset's ``[preset]``,
        :mod:`uavpath.experiments.presets`); keyword ``overrides`` win. A ``[run]`` table that
        sets ``steps`` and not ``episodes`` runs for those steps (no episode limit)."""
        source = str(path)
        data = read_toml(path)
        unknown = set(data) - {"run", "agent", "env", "preset"}
        if unknown:
            raise ConfigError(sorted(unknown)[0], "unknown table (allowed: run, agent, env, preset)", source)
        for table in ("run", "agent", "env"):
            check_table(data.get(table, {}), table, source)
        for table in ("agent", "env"):
            if table in data.get("run", {}):
                raise ConfigError(f"run.{table}", f"is a table of its own: write its keys under [{table}], "
                                  f"not {table} = ... in [run]", source)
        kwargs = dict(data.get("run", {}), agent=data.get("agent", {}), env=data.get("env", {}))
        if "steps" in kwargs and "episodes" not in kwargs:
            kwargs["episodes"] = None  # as `--steps` does: the default episode count would cut the run short
        known = {f.name for f in dataclasses.fields(cls)}
        for key in kwargs:
            if key not in known:
                raise ConfigError(f"run.{key}", "unknown key", source)
        kwargs.update(overrides)
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(exc.field, exc.message, source) from None


def planned_steps(cfg: RunConfig) -> int | None:
    """The env steps a budget of ``cfg.steps`` trains (``None`` without one): the whole chunks of
    ``chunk × n_envs`` env steps that reach it. A :class:`ConfigError` if it is less than one
    chunk, which would train a whole chunk (``--steps 100`` with 1000 envs: 1 000 000 steps).

    Training stops only between jitted chunks. A shorter last chunk is not run instead: it
    would compile a second loop (most of a minute, cold) and move the chunk boundaries, where
    checkpoints and validation happen, so that N steps, stop, N more would no
    longer equal 2N straight.
    """
    if cfg.steps is None:
        return None
    per_chunk = cfg.chunk * cfg.n_envs
    if cfg.steps < per_chunk:
        raise ConfigError("steps", f"{cfg.steps} env steps is less than one chunk of {per_chunk} env steps "
                          f"(chunk {cfg.chunk} x n_envs {cfg.n_envs}), and training stops only between "
                          f"chunks: give at least {per_chunk}, or a smaller chunk")
    return -(-cfg.steps // per_chunk) * per_chunk


def make_env(cfg: RunConfig) -> functional.FunctionalEnv:
    """The training environment: the scenario, or a :func:`functional.mixture` of several with
    ``n_envs / len(scenarios)`` environments per entry of the list. A name listed k times weights
    the mixture: its k shares become one group of k times as many environments."""
    names = cfg.scenarios
    counts = {name: names.count(name) * (cfg.n_envs // len(names)) for name in dict.fromkeys(names)}
    envs = [functional.uavpath_env(name, **cfg.env) for name in counts]
    if len(envs) == 1:
        return envs[0]
    return functional.mixture(envs, list(counts.values()))


def first_params(cfg: RunConfig):
    """The env params of the (first) training scenario: for pictures, export and observation bounds."""
    return make_params(cfg.scenarios[0], **cfg.env)


def manifest_config(run_dir: str | Path) -> RunConfig:
    """The RunConfig a run folder was started with; a :class:`ConfigError` naming its
    ``run.json`` if that config is not a valid one (an unknown key, a bad value)."""
    source = str(Path(run_dir) / rundir.MANIFEST)
    data = resume_checks.migrate(rundir.read_manifest(run_dir)["config"], source)
    return RunConfig.from_dict(data, source=source)


CHECKPOINTS = ("auto", "selected", "last")


def load_run(run_dir: str | Path, which: str = "auto"):
    """``(RunConfig, agent config, agent, metadata)`` of a run folder.

    ``which``: ``"last"`` the agent of ``checkpoint.npz`` (the last weights), ``"selected"`` the
    one a validating run kept in ``selected.npz`` (:mod:`uavpath.experiments.validation`),
    ``"auto"`` selected where the run has one, else last. The metadata's ``env_step`` is the
    agent's; ``"checkpoint"`` says which was loaded, ``"validation"`` (selected only) its row.
    """
    if which not in CHECKPOINTS:
        raise ValueError(f"unknown checkpoint {which!r}: use one of {', '.join(CHECKPOINTS)}")
    run_dir = Path(run_dir)
    cfg = manifest_config(run_dir)
    agent_cfg = cfg.agent_config()
    # Only shapes and dtypes: a concrete carry would allocate the replay buffer and reset envs.
    template = jax.eval_shape(lambda: loop.init_carry(make_env(cfg), agent_cfg, cfg.seed, cfg.n_envs))
    if which == "selected" or (which == "auto" and validation.has_selected(run_dir)):
        if not validation.has_selected(run_dir):
            raise checkpoint.CheckpointError(
                f"{run_dir}: no {validation.SELECTED_FILE} (the run does not validate, or has not yet)")
        agent, meta = validation.load_selected(run_dir, like=template.agent, config=cfg.to_dict())
        return cfg, agent_cfg, agent, {"env_step": meta["validation"]["env_step"], "checkpoint": "selected",
                                       "validation": meta["validation"]}
    path = checkpoint.latest(run_dir)
    if path is None:
        raise checkpoint.CheckpointError(f"{run_dir}: no checkpoint to evaluate")
    carry, meta = checkpoint.load(path, like=template)
    return cfg, agent_cfg, carry.agent, {**meta, "checkpoint": "last"}
