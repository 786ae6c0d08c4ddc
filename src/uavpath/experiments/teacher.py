"""The teacher of a DAgger run: ``[run] teacher = RUN_DIR`` (``uavpath train --teacher RUN_DIR``).

A ppo student with ``[agent] distill_steps = N`` (:mod:`uavpath.agents.ppo`) is labelled by a
ppo run trained with ``[env] obs_obstacles = K`` on the same scenarios and the same world:
the teacher's observation is the student's followed by the K nearest obstacles' rows, which
the student's environment hands out as its privileged state, so the student sets
``[env] critic_obstacles = K`` (its critic reads them too) and no ``obs_obstacles``.
:func:`load` reads the teacher's greedy weights (``selected.npz`` where it validated, else
its last checkpoint) and refuses anything else in one line; the run folder records the
weights' SHA-256 in ``teacher.json`` (:func:`write_record`), and a resume whose teacher has
other weights is refused (:func:`check_record`) before anything is written.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavpath import files
from uavpath.agents import learners, ppo
from uavpath.experiments import checkpoint, config, rundir, validation
from uavpath.validate import ConfigError, UserError
from uavpath.world.config import EnvConfig

TEACHER_FILE = rundir.RunFile.TEACHER
# teacher.json, as write_record writes it (uavpath.files.check_shape)
RECORD_SHAPE = {"run_dir": str, "file": str, "sha256": str, "env_step": int, "obs_obstacles": int}


@dataclass(frozen=True)
class Teacher:
    agent: ppo.TrainState  # its greedy actor reads observation + K obstacle rows
    record: dict[str, Any]  # what teacher.json holds: run_dir, file, sha256, env_step, obs_obstacles


def check(student: config.RunConfig, teacher: config.RunConfig, source: str) -> int:
    """The teacher's ``obs_obstacles`` K if the teacher's RunConfig fits the student's, else a
    :class:`ConfigError` on ``teacher`` naming ``source`` (the teacher's folder)."""

    def fail(message: str) -> None:
        raise ConfigError("teacher", f"{source}: {message}")

    if not learners.of(teacher.agent_config()).teaches:
        teachers = ", ".join(learner.name for learner in learners.registered() if learner.teaches)
        fail(f"is a {teacher.algo} run; a teacher must be a run of {teachers}")
    k = int(teacher.env.get("obs_obstacles", 0))
    if not k:
        fail("was trained without [env] obs_obstacles; a teacher must read the K nearest obstacles")
    if sorted(set(teacher.scenarios)) != sorted(set(student.scenarios)):
        fail(f"was trained on {teacher.scenario}, the student trains on {student.scenario}")
    if student.env.get("obs_obstacles", 0):
        fail("the student's [env] obs_obstacles must be 0: it flies on what it senses")
    if student.env.get("critic_obstacles", 0) != k:
        fail(f"reads {k} obstacle rows: the student needs [env] critic_obstacles = {k} to hand them over "
             f"(it has {student.env.get('critic_obstacles', 0)})")
    mine = student.env_config.replace(obs_obstacles=k, critic_obstacles=0)
    theirs = teacher.env_config.replace(critic_obstacles=0)
    if mine != theirs:
        differ = [f for f in EnvConfig.__dataclass_fields__ if getattr(mine, f) != getattr(theirs, f)]
        fail(f"flies another world: its [env] differs from the student's in {', '.join(differ)}")
    return k


def load(student: config.RunConfig) -> Teacher:
    """The teacher of the student RunConfig ``student`` (its ``teacher`` folder), read by
    :func:`uavpath.experiments.config.load_run` and checked by :func:`check`; a
    :class:`ConfigError` on ``teacher`` if it cannot be read."""
    assert student.teacher is not None, "teacher.load needs a student RunConfig with a teacher folder"
    path = Path(student.teacher)
    try:
        cfg, _, agent, meta = config.load_run(path)
    except (UserError, OSError) as exc:
        raise ConfigError("teacher", f"{path}: cannot load a teacher run: {exc}") from None
    k = check(student, cfg, str(path))
    selected = meta["checkpoint"] == "selected"
    if selected:
        _warn_if_weak(path, meta["validation"])
    weights = path / (validation.SELECTED_FILE if selected else checkpoint.CHECKPOINT_FILE)
    record = {"run_dir": str(path.resolve()), "file": weights.name,
              "sha256": hashlib.sha256(weights.read_bytes()).hexdigest(),
              "env_step": int(meta["env_step"]), "obs_obstacles": k}
    return Teacher(agent=agent, record=record)


WEAK_SR = 50.0  # %: below this mean validation SR a teacher is named in a warning


def _warn_if_weak(path: Path, row: dict[str, Any]) -> None:
    """Warn on standard error if the teacher's selected weights flew their validation worlds
    below :data:`WEAK_SR` (a student imitates them: a teacher at 0 % teaches it to crash)."""
    rates = row["SR"] if isinstance(row.get("SR"), dict) else {}
    rates = {name: sr for name, sr in rates.items() if isinstance(sr, (int, float))}
    if rates and (mean := sum(rates.values()) / len(rates)) < WEAK_SR:
        each = ", ".join(f"{name} {sr:.1f}" for name, sr in rates.items())
        print(f"warning: the teacher {path} flew its validation worlds at a mean success rate of "
              f"{mean:.1f} % ({each}; env step {row.get('env_step')}): the student learns its actions; "
              "train the teacher longer first (uavpath train --preset ppo-teacher)", file=sys.stderr)


def write_record(run_dir: Path, teacher: Teacher) -> None:
    """``teacher.json`` of a new DAgger run."""
    files.atomic_write_text(run_dir / TEACHER_FILE, json.dumps(teacher.record, indent=2) + "\n")


def check_record(run_dir: Path, teacher: Teacher) -> None:
    """A ``rundir.RunDirError`` unless ``run_dir`` was distilled from ``teacher``'s weights."""
    path = run_dir / TEACHER_FILE
    try:
        saved = files.read_json(path, RECORD_SHAPE)
    except files.DamagedFile as exc:  # names the file and the key
        raise rundir.RunDirError(f"cannot resume {run_dir}: {exc}") from None
    except OSError as exc:
        raise rundir.RunDirError(f"{path}: cannot read the record of the run's teacher "
                                 f"({exc.strerror or exc})") from None
    if saved["sha256"] != teacher.record["sha256"]:
        raise rundir.RunDirError(
            f"cannot resume {run_dir} with the teacher {teacher.record['run_dir']}: its weights "
            f"({teacher.record['sha256'][:12]}) are not those the run was distilled from "
            f"({str(saved.get('sha256'))[:12]}, {saved.get('run_dir')})")
