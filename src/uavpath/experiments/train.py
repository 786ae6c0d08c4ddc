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

Its config (:class:`~uavpath.experiments.config.RunConfig`, the environment it builds, and the
reader of a run folder: ``load_run``) is :mod:`uavpath.experiments.config`'s, re-exported here.
This file reads in the order a run happens: the resume's budget check, :func:`run` as its
steps (start or restore, then per chunk: train, log, snapshots, validate, save), those steps,
and the summary of a finished run folder.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np

from uavpath.agents import functional, loop
from uavpath.experiments import checkpoint, episodes, resume_checks, rollout, rundir, validation
from uavpath.experiments import teacher as teachers
from uavpath.experiments.config import (  # noqa: F401  (re-exported: the run's config and its reader)
    CHECKPOINTS,
    MAX_COUNT,
    MAX_SEED,
    RunConfig,
    first_params,
    load_run,
    make_env,
    manifest_config,
    planned_steps,
)
from uavpath.experiments.episodes import EPISODES_FILE, OUTCOMES, read_episodes
from uavpath.experiments.logs import INFO_KEYS, Logs, episode_rows
from uavpath.experiments.memory import memory_estimate  # noqa: F401  (re-exported)
from uavpath.experiments.resume_checks import METRICS_FILE, RESUMABLE
from uavpath.experiments.rollout import greedy_action, greedy_policy  # noqa: F401  (re-exported)

__all__ = ["CHECKPOINTS", "MAX_COUNT", "MAX_SEED", "RunConfig", "TrainingDiverged", "check_resume_budget",
           "first_params", "greedy_action", "greedy_policy", "load_run", "make_env", "manifest_config",
           "memory_estimate", "planned_steps", "run", "summary"]


class TrainingDiverged(RuntimeError):
    """A loss or a parameter became NaN or infinite."""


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
        cfg.check_memory()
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
                assert interrupt.signum is not None, "a requested interrupt has its signal number"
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
        assert interrupt.signum is not None, "a requested interrupt has its signal number"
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
    return None if cfg.teacher is None else teachers.load(cfg)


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
        policy = rollout.greedy_policy(r.agent_cfg, r.carry.agent)
        params = first_params(cfg)
        episode = render.rollout(params, key, policy, int(params.max_steps))
        path = r.run_dir / rundir.RunFile.SNAPSHOTS / f"episode_{ep + 1:06d}.png"
        render.save_picture(path, params, episode.states[-1], trail=episode.trail,
                            title=f"{cfg.algo} on {cfg.scenario} · after {ep + 1} episodes · "
                                  f"{render.outcome(episode).replace('_', ' ')}")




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

