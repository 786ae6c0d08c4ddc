"""One training run, end to end: jitted chunks, logs, checkpoints, resume.

``uavpath train --algo itd3 --scenario E1 --episodes 2000 --seed 0 --out runs/itd3-e1`` runs
:func:`run`. The learning itself is :func:`uavpath.agents.loop.train_chunk`, a jitted
``lax.scan`` of ``chunk`` environment steps with the environment inside; between chunks this
module returns to Python only to

* append finished episodes to ``episodes.csv`` (return, length, outcome) and the learner's
  chunk means to ``metrics.jsonl`` (and TensorBoard events when ``tensorboardX`` is installed),
* show progress (episodes, success rate of the last 100, return, env-steps/s, ETA),
* stop on a non-finite loss or parameter, naming the step and keeping the last good checkpoint,
* write a checkpoint every ``checkpoint_every`` chunks, at the end, and on SIGINT/SIGTERM.

A checkpoint holds the whole :class:`~uavpath.agents.loop.Carry` (networks, optimiser states,
replay with priorities, environment states, keys, counters) and how many log rows existed
when it was written; ``--resume`` truncates the logs back to that point, so a run killed at
any moment resumes exactly where its last checkpoint left it: N steps, stop, N more gives
the same parameters as 2N straight.

The run folder holds ``run.json`` (resolved config, seed, command, versions), the logs,
``checkpoint.npz`` and, with ``--snapshot-every K``, a 3-D picture of one greedy episode every
K episodes in ``snapshots/``.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import functools
import math
import os
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import numpy as np

from uavpath import files
from uavpath.agents import PRESETS, functional, loop, ppo, td3
from uavpath.agents.replay import ReplayConfig
from uavpath.experiments import checkpoint, resume_checks, rundir, validation
from uavpath.experiments.episodes import EPISODE_FIELDS, EPISODES_FILE, OUTCOMES, read_episodes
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
from uavpath.world.env import ACTION_SIZE, make_params, obs_size
from uavpath.world.observation import ObsLayout

# May differ between the first run and a resume: how long to train, how often to write.
MAX_SEED = 2**31 - 1  # evaluation adds 1 000 000; JAX's PRNGKey folds seeds >= 2^32 onto others
MAX_COUNT = 2**31 - 1  # env steps and episodes: the step counters are int32


class TrainingDiverged(RuntimeError):
    """A loss or a parameter became NaN or infinite."""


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
        if self.env.get("critic_obstacles") and not isinstance(agent, ppo.PPOConfig):
            raise ConfigError("env.critic_obstacles", f"is ppo's asymmetric critic; {self.algo}'s critics "
                              "learn Q(observation, action) from a replay buffer that holds no privileged "
                              "state: set it to 0 or use --algo ppo")
        if len(set(names)) > 1:
            self._check_mixture()
        parts = memory_estimate(self, agent)
        field = max(parts, key=lambda name: parts[name][1])
        detail = ", ".join(f"{w} {format_bytes(n)}" for w, n in parts.values())
        check_memory(sum(n for _, n in parts.values()), field, f"training ({detail})")

    def _check_ppo(self) -> None:
        """A ppo chunk is whole iterations of whole minibatches; a teacher comes with distill_steps."""
        agent = self.agent_config()
        if self.teacher is not None and (not isinstance(self.teacher, str) or not self.teacher):
            raise ConfigError("teacher", f"must be a run folder, got {short_repr(self.teacher)}")
        distill = getattr(agent, "distill_steps", 0)
        if (self.teacher is None) != (distill == 0):
            raise ConfigError("teacher", "a teacher (--teacher RUN_DIR) and agent.distill_steps > 0 "
                              f"(ppo only) go together: got teacher {short_repr(self.teacher)}, "
                              f"distill_steps {distill}")
        if not isinstance(agent, ppo.PPOConfig):
            return
        if self.chunk % agent.num_steps:
            raise ConfigError("chunk", f"a ppo chunk is whole iterations: it must be a multiple of "
                              f"agent.num_steps = {agent.num_steps}, got {self.chunk}")
        if (why := ppo.batch_error(agent, self.n_envs)) is not None:
            raise ConfigError("n_envs", why)

    def _check_mixture(self) -> None:
        """The scenarios of a mixture must give observations of one size (one network sees them all)."""
        sizes = {}
        for name in dict.fromkeys(self.scenarios):
            try:
                sizes[name] = obs_size(make_params(name, **self.env))
            except ValueError as exc:  # ConfigError is one too: an unknown or invalid scenario
                raise ConfigError("scenario", getattr(exc, "message", str(exc))) from None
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


def check_resume_budget(cfg: RunConfig, run_dir: str | Path, taken: int | None = None) -> None:
    """Raise ``rundir.RunDirError`` if ``cfg.steps`` is below the ``taken`` env steps of the run
    in ``run_dir`` (default: those of its checkpoint's header): a resume never shrinks a run."""
    if taken is None:
        saved = checkpoint.latest(run_dir)
        taken = 0 if saved is None else int(checkpoint.metadata(saved)["env_step"])
    if cfg.steps is not None and cfg.steps < taken:
        raise rundir.RunDirError(
            f"cannot resume {run_dir} with a budget of {cfg.steps} env steps: it has taken {taken} "
            f"already; give --steps {taken} or more"
        )


def memory_estimate(cfg: RunConfig, agent: loop.Config) -> dict[str, tuple[str, int]]:
    """Rough bytes a run allocates, by part: ``{field to blame: (what, bytes)}``.

    The replay buffer (float32 observations, actions and rewards, a bool per transition, the
    priorities and sum tree of prioritised replay, the argsort of rank-based replay), the
    networks (parameters, targets, two Adam moments and the gradients of the actor and every
    critic), one batch through them
    (activations forward and backward, the target networks' forward), and a chunk's
    per-step records (about 16 float32 values per step and env).
    """
    f32 = 4
    obs = ObsLayout.from_env(cfg.env).size
    if isinstance(agent, ppo.PPOConfig):
        return _ppo_memory(cfg, agent, obs)
    replay = agent.replay
    transition = (2 * obs + ACTION_SIZE + 1) * f32 + 1
    buffer = replay.capacity * transition
    if replay.kind != "uniform":
        buffer += replay.capacity * f32
    if replay.kind == "prioritized":
        buffer += 2 * (1 << max(replay.capacity - 1, 0).bit_length()) * f32
    if replay.kind == "rank":
        buffer += replay.capacity * 16
    n_critics = getattr(agent, "n_critics", 2)
    actor_out = ACTION_SIZE if isinstance(agent, td3.TD3Config) else 2 * ACTION_SIZE

    def params(widths: tuple[int, ...]) -> int:
        return sum(a * b + b for a, b in zip(widths[:-1], widths[1:], strict=True))

    actor_params = params((obs, *agent.hidden, actor_out))
    n_params = actor_params + n_critics * params((obs + ACTION_SIZE, *agent.hidden, 1))
    networks = 5 * n_params * f32
    batch = 3 * agent.batch_size * (n_critics + 1) * sum(agent.hidden) * f32
    records = cfg.chunk * cfg.n_envs * 16 * f32
    return {
        "agent.replay.capacity": ("the replay buffer", buffer),
        "agent.hidden": ("the networks", networks),
        "agent.batch_size": ("a batch", batch),
        "chunk": ("a chunk's records", records),
    }


def _ppo_memory(cfg: RunConfig, agent: ppo.PPOConfig, obs: int) -> dict[str, tuple[str, int]]:
    """:func:`memory_estimate` of a ppo run: one iteration's rollout (per sample the normalised
    observation, the action, seven scalars and, shuffled, a copy; activations of both networks
    forward and backward for a minibatch), the networks (parameters, two Adam moments,
    gradients) and a chunk's records."""
    f32 = 4
    samples = agent.num_steps * cfg.n_envs
    rollout = 2 * samples * (obs + ACTION_SIZE + 7) * f32
    batch = 3 * samples // agent.num_minibatches * 2 * sum(agent.hidden) * f32
    sizes = (obs, *agent.hidden)
    layers = sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:], strict=True))
    networks = 4 * (2 * layers + agent.hidden[-1] * (ACTION_SIZE + 1)) * f32
    return {
        "agent.num_steps": ("a rollout", rollout),
        "agent.hidden": ("the networks", networks),
        "agent.num_minibatches": ("a minibatch", batch),
        "chunk": ("a chunk's records", cfg.chunk * cfg.n_envs * 16 * f32),
    }


# ---------------------------------------------------------------------------------------
# Logs
# ---------------------------------------------------------------------------------------
def _outcome(flags: dict[str, np.ndarray], i: int) -> str:
    for name in ("success", "collision", "out_of_bounds"):
        if flags[name][i]:
            return name
    return "timeout"


def _truncate_lines(path: Path, keep: int) -> None:
    """Keep the first ``keep`` lines of ``path`` byte for byte (rewritten atomically)."""
    lines = resume_checks.read_lines(path)
    if len(lines) > keep or (lines and not lines[-1].endswith(b"\n")):
        with files.atomic_writer(path, binary=True) as f:
            f.write(b"".join(line for line in lines[:keep] if line.endswith(b"\n")))


class _Logs:
    """episodes.csv, metrics.jsonl and (optionally) TensorBoard events of one run."""

    def __init__(self, run_dir: Path, episodes_logged: int, metrics_logged: int, resume_step: int | None):
        self.dir = run_dir
        self.episodes_csv = run_dir / EPISODES_FILE
        self.metrics_jsonl = run_dir / METRICS_FILE
        # Rows written after the checkpoint we resume from are replayed, so drop them.
        _truncate_lines(self.episodes_csv, episodes_logged + 1)  # + header
        _truncate_lines(self.metrics_jsonl, metrics_logged)
        if not self.episodes_csv.exists():
            files.atomic_write_text(self.episodes_csv, ",".join(EPISODE_FIELDS) + "\n")
        self.episodes = episodes_logged
        self.metrics = metrics_logged
        self.tb = _tensorboard(run_dir / "tb", resume_step)

    def add_episodes(self, rows: list[tuple]) -> None:
        if not rows:
            return
        fd = files.open_in_place(self.episodes_csv, os.O_WRONLY | os.O_APPEND)  # never through a link
        with os.fdopen(fd, "a", newline="") as f:
            csv.writer(f).writerows(rows)
            f.flush()
        self.episodes += len(rows)
        if self.tb is not None:
            for _, step, ret, length, outcome in rows:
                self.tb.add_scalar("episode/return", ret, step)
                self.tb.add_scalar("episode/length", length, step)
                self.tb.add_scalar("episode/success", float(outcome == "success"), step)

    def add_metrics(self, record: dict[str, Any]) -> None:
        files.append_jsonl(self.metrics_jsonl, record)
        self.metrics += 1
        if self.tb is not None:
            for k, v in record.items():
                if k != "env_step" and isinstance(v, float) and math.isfinite(v):
                    self.tb.add_scalar(f"train/{k}", v, record["env_step"])

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def _tensorboard(path: Path, resume_step: int | None):
    """A TensorBoard writer; on resume, events at or after ``resume_step`` (written after the
    checkpoint and replayed now) are purged so that TensorBoard shows each step once."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(path), purge_step=resume_step)


# ---------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------
def _finite(tree: Any) -> bool:
    floats = (x for x in jax.tree.leaves(tree) if np.issubdtype(x.dtype, np.floating))
    return all(bool(np.all(np.isfinite(x))) for x in floats)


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


def run(cfg: RunConfig, out: str | Path | None = None, resume: str | Path | None = None,
        command: list[str] | None = None) -> Path:
    """Train as ``cfg`` says into a new run folder ``out`` (or continue ``resume``).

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
        return _run(cfg, out, resume, command, interrupt, held)


def _run(cfg: RunConfig, out: str | Path | None, resume: str | Path | None, command: list[str] | None,
         interrupt: checkpoint.GracefulInterrupt, held: contextlib.ExitStack) -> Path:
    agent_cfg = cfg.agent_config()
    path = None
    if resume is None:
        planned_steps(cfg)
    else:
        run_dir = rundir.create(resume, "", resume=True)
        held.enter_context(rundir.lock(run_dir))
        manifest = rundir.check_resume(run_dir, cfg.to_dict(), may_change=RESUMABLE,
                                       migrate=resume_checks.migrate)
        if cfg.steps != manifest["config"].get("steps"):
            planned_steps(cfg)  # a budget set now; an old run keeps the one it was started with
        path = checkpoint.latest(run_dir)
        if path is None:
            resume_checks.check_never_checkpointed(run_dir, manifest)
    teacher = None
    if cfg.teacher is not None:
        from uavpath.experiments import teacher as teachers  # (it imports evaluate, which imports this)

        teacher = teachers.load(cfg)
        if resume is not None:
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
        recent = deque(recent_outcomes, maxlen=100)
        history = resume_checks.check_validation(path, meta, cfg.validate_every)
        resume_step = int(carry.t)
        check_resume_budget(cfg, run_dir, resume_step)
    else:
        if resume is None:
            if interrupt.requested:  # before the run folder exists: nothing written
                raise checkpoint.Interrupted(f"{interrupt.signal_name}: stopped before the run "
                                             "folder was made", interrupt.signum)
            run_dir = rundir.create(out, f"{cfg.algo}-{cfg.scenario.replace(',', '+')}")
            held.enter_context(rundir.lock(run_dir))
            rundir.write_manifest(run_dir, cfg.to_dict(), cfg.seed, command or [])
            if teacher is not None:
                teachers.write_record(run_dir, teacher)
            resume_step = None
        else:
            print(f"{run_dir} has no checkpoint (it was stopped before its first one): "
                  "starting it again from scratch", file=sys.stderr)
            for name in ("episodes.csv", METRICS_FILE, validation.VALIDATION_FILE, validation.SELECTED_FILE,
                         validation.SCHEMA1_FILE):
                (run_dir / name).unlink(missing_ok=True)
            resume_step = 0
        carry, episodes_logged, metrics_logged = None, 0, 0
        recent = deque(maxlen=100)
        history = []
    if resume is not None:  # every check has passed: record the resume and its budget in run.json
        rundir.record_resume(run_dir, cfg.to_dict(), resume_step, command or [],
                             migrate=resume_checks.migrate)
    logs = _Logs(run_dir, episodes_logged, metrics_logged, resume_step)
    if cfg.validate_every:
        validation.write_log(run_dir, history)  # rows made after the checkpoint are made again
    info_keys = ("success", "collision", "out_of_bounds")

    def save() -> None:
        checkpoint.save(
            run_dir / checkpoint.CHECKPOINT_FILE,
            carry,
            {
                "env_step": int(carry.t),
                "episodes_logged": logs.episodes,
                "metrics_logged": logs.metrics,
                "recent_outcomes": list(recent),
                "validation": history,
                "config": cfg.to_dict(),
            },
        )

    def validate(final: bool) -> bool:
        """Validate if due; True if this made a new best (written to selected.npz)."""
        n = int(carry.t) // (cfg.chunk * cfg.n_envs)  # chunks since the start: the same on resume
        if not cfg.validate_every or (n % cfg.validate_every and not final):
            return False
        history.append(validation.validate(agent_cfg, carry.agent, cfg.scenarios, cfg.env, cfg.seed,
                                           cfg.validate_episodes, int(carry.t)))
        validation.write_log(run_dir, history)
        if validation.best_index(history) != len(history) - 1:
            return False
        validation.save_selected(run_dir, carry.agent, history[-1], cfg.to_dict())
        return True

    def done() -> bool:
        by_steps = cfg.steps is not None and int(carry.t) >= cfg.steps
        return by_steps or (cfg.episodes is not None and logs.episodes >= cfg.episodes)

    bar = _progress(cfg, logs.episodes, 0 if carry is None else int(carry.t))
    if carry is None:
        carry = loop.init_carry(env, agent_cfg, cfg.seed, cfg.n_envs)  # one jitted call
    chunks = 0
    try:
        while not done() and not interrupt.requested:
            t0, wall = int(carry.t), time.perf_counter()
            new_carry, records = loop.train_chunk(env, agent_cfg, carry, cfg.chunk, info_keys,
                                                  None if teacher is None else teacher.agent)
            records = jax.device_get(records)
            metrics = {k: records[k] for k in records if k not in (*loop.STEP_RECORDS, *info_keys)}
            # NaN marks "no update this step" in the records; a diverged update shows
            # up as inf there or as NaN in the parameters.
            bad = [k for k, v in metrics.items() if np.any(np.isinf(v))]
            if bad or not _finite(new_carry.agent):
                what = bad[0] if bad else "a network parameter"
                saved = checkpoint.latest(run_dir)
                kept = f"the last good checkpoint {saved} is kept" if saved else "no checkpoint yet"
                raise TrainingDiverged(
                    f"{what} became non-finite between env steps {t0} and {int(new_carry.t)}; "
                    f"stopped, {kept}"
                )
            carry = new_carry
            rows = _episode_rows(records, t0, cfg.n_envs, logs.episodes)
            logs.add_episodes(rows)
            recent.extend(r[4] == "success" for r in rows)
            rate = cfg.chunk * cfg.n_envs / (time.perf_counter() - wall)
            logs.add_metrics(
                {"env_step": int(carry.t), "env_steps_per_s": rate,
                 **{k: _nanmean(v) for k, v in metrics.items()}}
            )
            chunks += 1
            if cfg.snapshot_every:
                _snapshots(run_dir, cfg, carry, agent_cfg, rows)
            # A new best is checkpointed at once, so selected.npz never holds a later step than
            # the checkpoint (but for a crash between the two writes, which the resume redoes).
            if validate(final=done()) or chunks % cfg.checkpoint_every == 0:
                save()
            _update_progress(bar, cfg, rows, recent, int(carry.t), rate, history)
        save()
        if interrupt.requested:
            print(f"\ninterrupted: checkpoint written at env step {int(carry.t)}; "
                  f"continue with: uavpath train --resume {run_dir}")
            raise checkpoint.Interrupted(f"{interrupt.signal_name}: checkpoint written at env step "
                                         f"{int(carry.t)} in {run_dir}", interrupt.signum)
    finally:
        logs.close()
        if bar is not None:
            bar.close()
    return run_dir


def _nanmean(v: np.ndarray) -> float | None:
    v = np.asarray(v, np.float64)
    return float(np.nanmean(v)) if np.isfinite(v).any() else None


def _episode_rows(records: dict[str, np.ndarray], t0: int, n_envs: int, first: int) -> list[tuple]:
    """The ``episodes.csv`` rows (:data:`EPISODE_FIELDS`) of a chunk's finished episodes,
    numbered from ``first``."""
    ended = loop.finished_episodes(records, t0, n_envs, ("success", "collision", "out_of_bounds"))
    columns = (ended["episode_end"], ended["episode_return"], ended["episode_length"])
    return [
        (first + j, int(end), round(float(ret), 6), int(length), _outcome(ended, j))
        for j, (end, ret, length) in enumerate(zip(*columns, strict=True))
    ]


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


@functools.partial(jax.jit, static_argnames="config")
def greedy_action(config, agent, obs: jax.Array) -> jax.Array:
    """The deterministic policy's action for one observation (36,)."""
    return loop.algorithm(config).act(agent, obs[None], jax.random.PRNGKey(0), explore=False)[0]


def greedy_policy(agent_cfg, agent):
    """A ``render.rollout`` policy ``(obs, rng) -> action`` flying the trained agent."""
    return lambda obs, rng: np.asarray(greedy_action(agent_cfg, agent, obs))


def _snapshots(run_dir: Path, cfg: RunConfig, carry, agent_cfg, rows) -> None:
    """A picture of one greedy episode each time the episode count passes a multiple of K."""
    from uavpath.world import render

    for ep, *_ in rows:
        if (ep + 1) % cfg.snapshot_every:
            continue
        key = jax.random.PRNGKey(cfg.seed * 1_000_003 + ep)
        policy = greedy_policy(agent_cfg, carry.agent)
        params = first_params(cfg)
        episode = render.rollout(params, key, policy, int(params.max_steps))
        path = run_dir / "snapshots" / f"episode_{ep + 1:06d}.png"
        render.save_picture(path, params, episode.states[-1], trail=episode.trail,
                            title=f"{cfg.algo} on {cfg.scenario} · after {ep + 1} episodes · "
                                  f"{render.outcome(episode).replace('_', ' ')}")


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
