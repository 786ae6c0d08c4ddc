"""One training run, end to end: jitted chunks, logs, checkpoints, resume.

``uavpath train --algo itd3 --scenario E1 --episodes 2000 --seed 0 --out runs/itd3-e1`` runs
:func:`run`. The learning itself is :func:`uavpath.agents.loop.train_chunk`, a jitted
``lax.scan`` of ``chunk`` environment steps with the environment inside; between chunks this
module returns to Python only to

* append finished episodes to ``episodes.csv`` (return, length, outcome; kept compressed as
  ``episodes.csv.gz`` once the run has finished) and the learner's
  chunk means to ``metrics.jsonl`` (and TensorBoard events when ``tensorboardX`` is installed;
  :mod:`uavpath.experiments.logs`),
* show progress (episodes, success rate of the last 100, return, env-steps/s, ETA),
* stop on a non-finite loss or parameter, naming the step and keeping the last good checkpoint,
* fly the greedy policy on validation worlds every ``validate_every`` chunks and keep the best
  actor (:mod:`uavpath.experiments.validation`),
* write a checkpoint every ``checkpoint_every`` chunks, at the end, and on SIGINT/SIGTERM.

A checkpoint holds the whole :class:`~uavpath.agents.loop.Carry` (networks, optimiser states,
replay with priorities, environment states, keys, counters) and how many log rows existed
when it was written; ``--resume`` truncates the logs back to that point, so a run killed at
any moment resumes exactly where its last checkpoint left it: N steps, stop, N more gives
the same parameters as 2N straight.

The run folder holds ``run.json`` (resolved config, seed, command, versions), the logs,
``checkpoint.npz`` and, with ``--snapshot-every K``, a 3-D picture of one greedy episode every
K episodes in ``snapshots/``.

This file reads in the order a run happens: its config (:class:`RunConfig`, the budget checks),
the environment it builds, :func:`run` as its steps (start or restore, then per chunk: train,
log, snapshots, validate, save), those steps, and the summary of a finished run folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import numpy as np

from uavpath.agents import PRESETS, functional, loop, ppo, ppo_gru
from uavpath.agents.replay import ReplayConfig
from uavpath.experiments import checkpoint, episodes, resume_checks, rollout, rundir, validation
from uavpath.experiments import teacher as teachers
from uavpath.experiments.episodes import EPISODES_FILE, OUTCOMES, read_episodes
from uavpath.experiments.logs import INFO_KEYS, Logs, episode_rows
from uavpath.experiments.memory import memory_estimate
from uavpath.experiments.resume_checks import METRICS_FILE, RESUMABLE
from uavpath.validate import (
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

__all__ = ["MAX_COUNT", "MAX_SEED", "RunConfig", "TrainingDiverged", "check_resume_budget", "first_params",
           "greedy_action", "greedy_policy", "make_env", "manifest_config", "memory_estimate",
           "planned_steps", "run", "summary"]

MAX_SEED = 2**31 - 1  # evaluation adds 1 000 000; JAX's PRNGKey folds seeds >= 2^32 onto others
MAX_COUNT = 2**31 - 1  # env steps and episodes: the step counters are int32


class TrainingDiverged(RuntimeError):
    """A loss or a parameter became NaN or infinite."""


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
    chunk records together must fit in this machine's memory (:func:`memory_estimate`).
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
        self._check_ppo()
        if self.episodes is None and self.steps is None:
            raise ConfigError("episodes", "set episodes or steps")
        if self.episodes is not None:
            check_int(self.episodes, "episodes", 1, MAX_COUNT)
        if self.steps is not None:
            check_int(self.steps, "steps", 1, MAX_COUNT)
        check_bool(self.progress, "progress")
        check_table(self.agent, "agent")
        check_table(self.env, "env")
        agent = self.agent_config()  # validates the overrides
        EnvConfig.from_dict(self.env)
        if self.env.get("critic_obstacles") and (not isinstance(agent, ppo.PPOConfig)
                                                 or isinstance(agent, ppo_gru.PPOGRUConfig)):
            raise ConfigError("env.critic_obstacles", f"is ppo's asymmetric critic; {self.algo}'s critics "
                              "do not read privileged state: set it to 0 or use --algo ppo")
        if len(set(names)) > 1:
            self._check_mixture()
        parts = memory_estimate(self, agent)
        field = max(parts, key=lambda name: parts[name][1])
        detail = ", ".join(f"{w} {format_bytes(n)}" for w, n in parts.values())
        check_memory(sum(n for _, n in parts.values()), field, f"training ({detail})")

    def _check_ppo(self) -> None:
        """A ppo (or ppo-gru) chunk is whole iterations of whole minibatches; a teacher comes
        with distill_steps."""
        agent = self.agent_config()
        if self.teacher is not None and (not isinstance(self.teacher, str) or not self.teacher):
            raise ConfigError("teacher", f"must be a run folder, got {short_repr(self.teacher)}")
        distill = getattr(agent, "distill_steps", 0)
        if (self.teacher is None) != (distill == 0):
            raise ConfigError("teacher", "a teacher (--teacher RUN_DIR, e.g. a run of `uavpath train "
                              "--preset ppo-teacher`) and agent.distill_steps > 0 (ppo only) go "
                              f"together: got teacher {short_repr(self.teacher)}, distill_steps {distill}")
        if not isinstance(agent, ppo.PPOConfig):
            return
        if self.chunk % agent.num_steps:
            raise ConfigError("chunk", f"a ppo chunk is whole iterations: it must be a multiple of "
                              f"agent.num_steps = {agent.num_steps}, got {self.chunk}")
        if (why := loop.algorithm(agent).batch_error(agent, self.n_envs)) is not None:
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


def check_resume_budget(cfg: RunConfig, run_dir: str | Path, taken: int | None = None,
                        finished: int | None = None) -> None:
    """Raise ``rundir.RunDirError`` if ``cfg.steps`` is below the ``taken`` env steps, or
    ``cfg.episodes`` below the ``finished`` episodes, of the run in ``run_dir`` (default: those
    of its checkpoint's header): a resume never shrinks a run's budget."""
    if taken is None or finished is None:
        saved = checkpoint.latest(run_dir)
        meta = {} if saved is None else checkpoint.metadata(saved)
        # a damaged count is resume_checks.check_checkpoint's to report, with the file's name
        count = lambda key: v if isinstance(v := meta.get(key), int) else 0  # noqa: E731
        taken = count("env_step") if taken is None else taken
        finished = count("episodes_logged") if finished is None else finished
    if cfg.steps is not None and cfg.steps < taken:
        raise rundir.RunDirError(
            f"cannot resume {run_dir} with a budget of {cfg.steps} env steps: it has taken {taken} "
            f"already; give --steps {taken} or more"
        )
    if cfg.episodes is not None and cfg.episodes < finished:
        raise rundir.RunDirError(
            f"cannot resume {run_dir} with a budget of {cfg.episodes} episodes: it has finished "
            f"{finished} already; give --episodes {finished} or more"
        )


# ---------------------------------------------------------------------------------------
# What a run builds
# ---------------------------------------------------------------------------------------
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


@dataclass
class _Run:
    """A run between chunks: what it trains and where, and what it carries from chunk to chunk."""

    cfg: RunConfig
    agent_cfg: loop.Config
    env: functional.FunctionalEnv
    run_dir: Path
    logs: Logs
    carry: Any  # loop.Carry; None until the first chunk of a fresh start is prepared
    recent: deque  # the outcomes of the last 100 episodes, True for a success
    history: list[dict[str, Any]]  # the validation rows so far
    teacher: Any = None  # DAgger's teacher (uavpath.experiments.teacher.Teacher), or None


# ---------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------
def run(cfg: RunConfig, out: str | Path | None = None, resume: str | Path | None = None,
        command: list[str] | None = None,
        until: Callable[[int, list[dict[str, Any]]], bool] | None = None,
        preset: str | None = None) -> Path:
    """Train as ``cfg`` says into a new run folder ``out`` (or continue ``resume``); a new
    run's ``run.json`` records ``command`` and the name of the ``preset`` ``cfg`` was made from.

    ``until(env_step, validation_rows)``, if given, is called after every chunk (after its
    validation, if one was due) with the env steps taken and the validation rows so far
    (``validation.jsonl``'s, without their ``best`` marks); when it returns true the run stops
    there, before its budget, writing its checkpoint as at the end.

    Returns the run folder. Raises :class:`TrainingDiverged` on NaN/inf, ConfigError on a bad
    config or a budget of env steps below one chunk (:func:`planned_steps`),
    ``rundir.RunDirError`` on a resume whose budget is below the steps it has taken, whose
    config differs, whose logs are damaged, whose folder holds a symbolic link or whose folder
    another process holds (``rundir.FolderInUse``), ``checkpoint.CheckpointError``
    on a corrupt, mismatched or foreign checkpoint (never a silent fresh start). Everything a
    resume reads is checked before anything is written.

    The folder is locked (:func:`uavpath.experiments.rundir.lock`) while the run writes. A
    resumed folder without a checkpoint (stopped before its first one) starts again from
    scratch in place. SIGINT/SIGTERM are caught from the first line on, before any JAX work:
    one that arrives during set-up ends the run before its first chunk (before anything is
    written if no run folder exists yet, else writing the checkpoint), one during training
    after the current chunk, with a checkpoint; either way :class:`checkpoint.Interrupted`
    is raised then (its ``exit_status`` 130 or 143 is the CLI's).
    """
    with checkpoint.GracefulInterrupt() as interrupt, contextlib.ExitStack() as held:
        if resume is None:
            r = _start(cfg, out, command, interrupt, held, preset)
        else:
            r = _restore(cfg, resume, command, held)
        if cfg.validate_every:
            validation.write_log(r.run_dir, r.history)  # rows made after the checkpoint are made again
        bar = _progress(cfg, r.logs.episodes, 0 if r.carry is None else int(r.carry.t))
        if r.carry is None:
            r.carry = loop.init_carry(r.env, r.agent_cfg, cfg.seed, cfg.n_envs)  # one jitted call
        chunks, stopped = 0, False
        try:
            while not _done(r) and not stopped and not interrupt.requested:
                t0, started, records = _train_chunk(r)
                rows, rate = _log_chunk(r, t0, started, records)
                chunks += 1
                if cfg.snapshot_every:
                    _snapshots(r, rows)
                # A new best is checkpointed at once, so selected.npz never holds a later step than
                # the checkpoint (but for a crash between the two writes, which the resume redoes).
                if _validate(r, final=_done(r)) or chunks % cfg.checkpoint_every == 0:
                    _save(r)
                stopped = until is not None and bool(until(int(r.carry.t), list(r.history)))
                _update_progress(bar, cfg, rows, r.recent, int(r.carry.t), rate, r.history)
            _save(r)
            if interrupt.requested:
                print(f"\ninterrupted: checkpoint written at env step {int(r.carry.t)}; "
                      f"continue with: uavpath train --resume {r.run_dir}")
                raise checkpoint.Interrupted(f"{interrupt.signal_name}: checkpoint written at env step "
                                             f"{int(r.carry.t)} in {r.run_dir}", interrupt.signum)
            episodes.compress_log(r.run_dir)  # finished: kept as episodes.csv.gz (a resume unpacks it)
        finally:
            r.logs.close()
            if bar is not None:
                bar.close()
        return r.run_dir


def _start(cfg: RunConfig, out: str | Path | None, command: list[str] | None,
           interrupt: checkpoint.GracefulInterrupt, held: contextlib.ExitStack, preset: str | None) -> _Run:
    """A fresh run: its budget checked, its folder made, locked and given its ``run.json``."""
    agent_cfg = cfg.agent_config()
    planned_steps(cfg)
    teacher = _teacher(cfg)
    env = make_env(cfg)
    if interrupt.requested:  # before the run folder exists: nothing written
        raise checkpoint.Interrupted(f"{interrupt.signal_name}: stopped before the run "
                                     "folder was made", interrupt.signum)
    run_dir = rundir.create(out, f"{cfg.algo}-{cfg.scenario.replace(',', '+')}")
    held.enter_context(rundir.lock(run_dir))
    rundir.write_manifest(run_dir, cfg.to_dict(), cfg.seed, command or [], preset)
    if teacher is not None:
        teachers.write_record(run_dir, teacher)
    return _Run(cfg, agent_cfg, env, run_dir, Logs(run_dir, 0, 0, None), None, deque(maxlen=100), [],
                teacher)


def _restore(cfg: RunConfig, resume: str | Path, command: list[str] | None,
             held: contextlib.ExitStack) -> _Run:
    """A resumed run at its checkpoint, every file it reads checked first; a folder stopped
    before its first checkpoint is emptied of its logs and starts again from scratch."""
    agent_cfg = cfg.agent_config()
    run_dir = rundir.create(resume, "", resume=True)
    held.enter_context(rundir.lock(run_dir))
    manifest = rundir.check_resume(run_dir, cfg.to_dict(), may_change=RESUMABLE,
                                   migrate=resume_checks.migrate)
    if cfg.steps != manifest["config"].get("steps"):
        planned_steps(cfg)  # a budget set now; an old run keeps the one it was started with
    path = checkpoint.latest(run_dir)
    if path is None:
        resume_checks.check_never_checkpointed(run_dir, manifest)
    teacher = _teacher(cfg)
    if teacher is not None:
        teachers.check_record(run_dir, teacher)
    env = make_env(cfg)
    if path is not None:
        # Shapes only: a concrete carry would allocate the replay buffer and reset the envs.
        template = jax.eval_shape(lambda: loop.init_carry(env, agent_cfg, cfg.seed, cfg.n_envs))
        carry, meta = checkpoint.load(path, like=template)
        episodes_logged, metrics_logged, recent_outcomes = resume_checks.check_checkpoint(
            path, meta, cfg.to_dict(), int(carry.t)
        )
        resume_checks.check_logs(run_dir, episodes_logged, metrics_logged)
        history = resume_checks.check_validation(path, meta, cfg.validate_every)
        resume_step = int(carry.t)
        check_resume_budget(cfg, run_dir, resume_step, episodes_logged)
    else:
        print(f"{run_dir} has no checkpoint (it was stopped before its first one): "
              "starting it again from scratch", file=sys.stderr)
        for name in (EPISODES_FILE, METRICS_FILE, validation.VALIDATION_FILE, validation.SELECTED_FILE,
                     validation.SCHEMA1_FILE):
            (run_dir / name).unlink(missing_ok=True)
        carry, episodes_logged, metrics_logged, recent_outcomes, history = None, 0, 0, [], []
        resume_step = 0
    # every check has passed: record the resume and its budget in run.json
    episodes.decompress_log(run_dir)  # a finished run's log is appended to as plain CSV again
    rundir.record_resume(run_dir, cfg.to_dict(), resume_step, command or [], migrate=resume_checks.migrate)
    logs = Logs(run_dir, episodes_logged, metrics_logged, resume_step)
    return _Run(cfg, agent_cfg, env, run_dir, logs, carry, deque(recent_outcomes, maxlen=100), history,
                teacher)


def _teacher(cfg: RunConfig):
    """DAgger's teacher of ``cfg`` (loaded and checked: :mod:`uavpath.experiments.teacher`), or None."""
    return None if cfg.teacher is None else teachers.load(cfg, load_run)


def _progress(cfg: RunConfig, episodes: int, steps: int):
    if not cfg.progress:
        return None
    from tqdm.auto import tqdm

    # Named as such until the first chunk returns: compiling it (cold) takes most of a minute.
    if cfg.steps is not None:
        bar = tqdm(total=cfg.steps, initial=steps, unit="step", dynamic_ncols=True)
    else:
        bar = tqdm(total=cfg.episodes, initial=episodes, unit="ep", dynamic_ncols=True)
    bar.set_description("compiling")
    return bar


def _done(r: _Run) -> bool:
    """The budget is spent: ``steps`` env steps taken or ``episodes`` episodes finished."""
    by_steps = r.cfg.steps is not None and int(r.carry.t) >= r.cfg.steps
    return by_steps or (r.cfg.episodes is not None and r.logs.episodes >= r.cfg.episodes)


def _train_chunk(r: _Run) -> tuple[int, float, dict[str, np.ndarray]]:
    """One jitted chunk: ``r.carry`` moves on; ``(env step before, its start time, the records)``.
    A :class:`TrainingDiverged` instead if a loss or a parameter became non-finite."""
    t0, started = int(r.carry.t), time.perf_counter()
    carry, records = loop.train_chunk(r.env, r.agent_cfg, r.carry, r.cfg.chunk, INFO_KEYS,
                                      None if r.teacher is None else r.teacher.agent)
    records = jax.device_get(records)
    # NaN marks "no update this step" in the records; a diverged update shows
    # up as inf there or as NaN in the parameters.
    bad = [k for k, v in _learner_records(records).items() if np.any(np.isinf(v))]
    if bad or not _finite(carry.agent):
        what = bad[0] if bad else "a network parameter"
        saved = checkpoint.latest(r.run_dir)
        kept = f"the last good checkpoint {saved} is kept" if saved else "no checkpoint yet"
        raise TrainingDiverged(f"{what} became non-finite between env steps {t0} and {int(carry.t)}; "
                               f"stopped, {kept}")
    r.carry = carry
    return t0, started, records


def _learner_records(records: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The learner's records of a chunk (losses, Q-values, ...), not the steps' own."""
    return {k: records[k] for k in records if k not in (*loop.STEP_RECORDS, *INFO_KEYS)}


def _finite(tree: Any) -> bool:
    floats = (x for x in jax.tree.leaves(tree) if np.issubdtype(x.dtype, np.floating))
    return all(bool(np.all(np.isfinite(x))) for x in floats)


def _log_chunk(r: _Run, t0: int, started: float, records: dict[str, np.ndarray]) -> tuple[list[tuple], float]:
    """The chunk's finished episodes to ``episodes.csv`` and its learner means to
    ``metrics.jsonl``; ``(the episode rows, env steps per second)``."""
    rows = episode_rows(records, t0, r.cfg.n_envs, r.logs.episodes)
    r.logs.add_episodes(rows)
    r.recent.extend(row[4] == "success" for row in rows)
    rate = r.cfg.chunk * r.cfg.n_envs / (time.perf_counter() - started)
    r.logs.add_metrics({"env_step": int(r.carry.t), "env_steps_per_s": rate,
                        **{k: _nanmean(v) for k, v in _learner_records(records).items()}})
    return rows, rate


def _nanmean(v: np.ndarray) -> float | None:
    v = np.asarray(v, np.float64)
    return float(np.nanmean(v)) if np.isfinite(v).any() else None


def _snapshots(r: _Run, rows: list[tuple]) -> None:
    """A picture of one greedy episode each time the episode count passes a multiple of K."""
    from uavpath.world import render

    cfg = r.cfg
    for ep, *_ in rows:
        if (ep + 1) % cfg.snapshot_every:
            continue
        key = jax.random.PRNGKey(cfg.seed * 1_000_003 + ep)
        policy = greedy_policy(r.agent_cfg, r.carry.agent)
        params = first_params(cfg)
        episode = render.rollout(params, key, policy, int(params.max_steps))
        path = r.run_dir / rundir.RunFile.SNAPSHOTS / f"episode_{ep + 1:06d}.png"
        render.save_picture(path, params, episode.states[-1], trail=episode.trail,
                            title=f"{cfg.algo} on {cfg.scenario} · after {ep + 1} episodes · "
                                  f"{render.outcome(episode).replace('_', ' ')}")


@functools.partial(jax.jit, static_argnames="config")
def greedy_action(config, agent, obs: jax.Array) -> jax.Array:
    """The deterministic policy's action for one observation (36,)."""
    return loop.algorithm(config).act(agent, obs[None], jax.random.PRNGKey(0), explore=False)[0]


def greedy_policy(agent_cfg, agent):
    """A ``render.rollout`` policy ``(obs, rng) -> action`` flying the trained agent; a
    ``render.Recurrent`` one for a recurrent agent (its memory reset at each episode's start)."""
    greedy = rollout.Greedy(agent_cfg, agent)
    if greedy.recurrent:
        from uavpath.world import render

        return render.jitted(greedy)
    return lambda obs, rng: np.asarray(greedy_action(agent_cfg, agent, obs))


def _validate(r: _Run, final: bool) -> bool:
    """Validate if due (every ``validate_every`` chunks, and at the end when ``final``); True if
    this made a new best (written to selected.npz)."""
    cfg = r.cfg
    n = int(r.carry.t) // (cfg.chunk * cfg.n_envs)  # chunks since the start: the same on resume
    if not cfg.validate_every or (n % cfg.validate_every and not final):
        return False
    r.history.append(validation.validate(r.agent_cfg, r.carry.agent, cfg.scenarios, cfg.env, cfg.seed,
                                         cfg.validate_episodes, int(r.carry.t)))
    validation.write_log(r.run_dir, r.history)
    if validation.best_index(r.history) != len(r.history) - 1:
        return False
    validation.save_selected(r.run_dir, r.carry.agent, r.history[-1], cfg.to_dict())
    return True


def _save(r: _Run) -> None:
    """The checkpoint: the whole carry, and the log rows, recent outcomes and validation rows
    it stands for."""
    checkpoint.save(
        r.run_dir / checkpoint.CHECKPOINT_FILE,
        r.carry,
        {
            "env_step": int(r.carry.t),
            "episodes_logged": r.logs.episodes,
            "metrics_logged": r.logs.metrics,
            "recent_outcomes": list(r.recent),
            "validation": r.history,
            "config": r.cfg.to_dict(),
        },
    )


def _update_progress(bar, cfg: RunConfig, rows, recent, t: int, rate: float, history) -> None:
    if bar is None:
        return
    bar.set_description("training", refresh=False)
    bar.update(cfg.chunk * cfg.n_envs if cfg.steps is not None else len(rows))
    postfix = {"SR100": f"{100 * np.mean(recent):.0f}%" if recent else "-", "steps/s": f"{rate:,.0f}"}
    if rows:
        postfix["return"] = f"{np.mean([r[2] for r in rows]):.1f}"
    if history:
        postfix["best val SR"] = f"{history[validation.best_index(history)]['score'][0]:.1f}%"
    bar.set_postfix(postfix, refresh=False)


# ---------------------------------------------------------------------------------------
# A finished run folder
# ---------------------------------------------------------------------------------------

def summary(run_dir: str | Path) -> dict[str, Any]:
    """Episodes, env steps taken (as of the checkpoint), success rate of the last 100 and mean
    return of a run, for printing."""
    ep = read_episodes(run_dir)
    last = ep["outcome"][-100:]
    saved = checkpoint.latest(run_dir)
    if saved is not None:
        steps = int(checkpoint.metadata(saved)["env_step"])
    else:
        steps = int(ep["env_step"][-1]) if len(ep["env_step"]) else 0
    return {
        "episodes": int(len(ep["episode"])),
        "env_steps": steps,
        "success_rate_last_100": float(np.mean(last == "success")) if len(last) else 0.0,
        "mean_return_last_100": float(np.mean(ep["return"][-100:])) if len(last) else 0.0,
        **{f"{o}_last_100": float(np.mean(last == o)) if len(last) else 0.0 for o in OUTCOMES},
    }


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
