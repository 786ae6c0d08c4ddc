"""Checks before a run folder is resumed: everything a resume reads, before anything is written.

A checkpoint must have been written by this run (its stored config equals ``run.json``'s but
for the :data:`RESUMABLE` keys), its metadata must agree with its state, and the logs must hold
every row the checkpoint counts, intact. A folder without a checkpoint restarts from scratch
only if it never had one.

Run folders of older versions (``run.json``'s ``schema``, :data:`uavpath.experiments.rundir.SCHEMA`)
load through one function, :func:`migrate`, which turns any config they hold (in ``run.json`` or
in a checkpoint) into the config of this version.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uavpath.experiments import checkpoint, episodes, rundir
from uavpath.experiments.episodes import EPISODE_FIELDS, OUTCOMES
from uavpath.validate import ConfigError, short_repr

# Run settings a resume may change: the budget, the checkpoint and snapshot cadence, the bar.
# The teacher's folder may move: its weights' SHA-256 in teacher.json is what must stay.
RESUMABLE = ("episodes", "steps", "checkpoint_every", "snapshot_every", "progress", "teacher")
# Schema 1 (before run.json had a "schema"): run settings added after the first checkpoints,
# each with the value the versions before them ran with; a config that lacks one ran with it.
ADDED = {"validate_every": 0, "validate_episodes": 200, "teacher": None}
# Schema 2 removed these settings (dotted keys), each with the value that turned it off: a
# config holding one at that value ran as this version runs; at any other value it needs the
# code that had the setting, the commit REMOVED_AFTER (its record: CHANGELOG.md).
REMOVED = {"speed_ramp": 0, "demo_episodes": 0, "demo_scenarios": "", "demo_ratio": 0.0,
           "agent.reset_every": 0, "agent.noise_color": 0.0, "agent.actor_average": 0.0,
           "env.lidar_rear": False}
REMOVED_AFTER = "a4bd09e"
METRICS_FILE = rundir.RunFile.METRICS


def migrate(config: dict[str, Any], source: str | None = None) -> dict[str, Any]:
    """A run config of any schema (``run.json``'s ``config``, or a checkpoint's) as this version's
    :class:`~uavpath.experiments.train.RunConfig` reads it; a config of this version is returned
    unchanged. Keys of :data:`ADDED` it lacks get their older value; keys of :data:`REMOVED` at
    their "off" value are dropped. A removed setting that was on is a ``ConfigError`` naming
    ``source``, the setting and the commit that still runs it."""
    out = {**ADDED, **config}
    for dotted, off in REMOVED.items():
        table, _, key = dotted.rpartition(".")
        holder = out.get(table) if table else out
        if not isinstance(holder, dict) or key not in holder:
            continue
        if holder[key] != off:
            raise ConfigError(dotted, f"is {short_repr(holder[key])}: the setting was removed in uavpath "
                              f"0.2 (CHANGELOG.md); run this folder with commit {REMOVED_AFTER}", source)
        holder = {k: v for k, v in holder.items() if k != key}
        out = {**out, table: holder} if table else holder
    return out


def check_checkpoint(
    path: Path, meta: dict[str, Any], config: dict[str, Any], t: int
) -> tuple[int, int, list]:
    """The log counts and recent outcomes a checkpoint's metadata gives, after checking that
    it was written by this run: the same ``config`` (the run's, as a dict) but for
    :data:`RESUMABLE` keys (algorithm, preset overrides, scenario, seed...) and the env step
    of its state."""
    stored = meta.get("config")
    if not isinstance(stored, dict):
        raise checkpoint.CheckpointError(
            f"{path}: its metadata holds no run config; it was not written by uavpath train"
        )
    refuse_foreign(path, stored, config, "; it cannot continue this run")
    counts: list[Any] = [meta.get(k) for k in ("env_step", "episodes_logged", "metrics_logged")]
    recent = meta.get("recent_outcomes")
    if not (all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts)
            and isinstance(recent, list) and all(isinstance(x, bool) for x in recent)):
        raise checkpoint.CheckpointError(
            f"{path}: its metadata lacks valid env_step, episodes_logged, metrics_logged or "
            "recent_outcomes"
        )
    if counts[0] != t:
        raise checkpoint.CheckpointError(f"{path}: its metadata says env step {counts[0]}, its state {t}")
    return counts[1], counts[2], recent


def check_validation(path: Path, meta: dict[str, Any], validate_every: int) -> list[dict[str, Any]]:
    """The validation rows a checkpoint's metadata holds (``[]`` for a run that does not
    validate, or one checkpointed before validation existed)."""
    rows = meta.get("validation", [])
    ok = isinstance(rows, list) and all(
        isinstance(r, dict) and isinstance(r.get("env_step"), int) and isinstance(r.get("score"), list)
        for r in rows
    )
    if not ok or (rows and not validate_every):
        raise checkpoint.CheckpointError(f"{path}: its metadata holds no valid validation rows")
    return rows


def check_checkpoint_belongs(run_dir: str | Path) -> None:
    """Raise ``checkpoint.CheckpointError`` if the checkpoint of ``run_dir`` was written by
    another run: its stored config differs from ``run.json``'s but for :data:`RESUMABLE` keys
    (another algorithm, seed or setting with the same shapes would otherwise load). Reads the
    header only; nothing happens without a checkpoint."""
    path = checkpoint.latest(run_dir)
    if path is None:
        return
    stored = checkpoint.metadata(path).get("config")
    manifest = rundir.read_manifest(run_dir)["config"]
    if not isinstance(stored, dict):
        raise checkpoint.CheckpointError(
            f"{path}: its metadata holds no run config; it was not written by uavpath train"
        )
    refuse_foreign(path, stored, manifest)


def refuse_foreign(path: Path, stored: dict[str, Any], config: dict[str, Any], then: str = "") -> None:
    """Raise ``checkpoint.CheckpointError`` if the checkpoint config ``stored`` differs from the
    run's ``config`` in any key but the :data:`RESUMABLE` ones, naming the first differences.
    Both are compared as :func:`migrate` gives them."""
    stored, config = migrate(stored, str(path)), migrate(config)  # compared and shown so
    diffs = rundir.differences(stored, config, RESUMABLE)
    if diffs:
        shown = "; ".join(
            f"{d}: checkpoint {rundir.lookup(stored, d)}, run {rundir.lookup(config, d)}" for d in diffs[:4]
        )
        raise checkpoint.CheckpointError(
            f"{path} was written by another run (it differs from the run's {rundir.MANIFEST} in "
            f"{len(diffs)} key(s): {shown}){then}"
        )


def check_never_checkpointed(run_dir: Path, manifest: dict[str, Any]) -> None:
    """Refuse to restart a run folder without a checkpoint unless it never had one: a run
    saves after its first ``checkpoint_every`` chunks, so more chunks in its metrics log mean
    that a checkpoint was written and has been lost since (restarting would discard them), and
    so does a compressed episode log, which only a finished run writes."""
    if (run_dir / episodes.COMPRESSED_FILE).exists():  # written after a run's final checkpoint
        raise checkpoint.CheckpointError(
            f"{run_dir}: no checkpoint to resume from, yet it holds {episodes.COMPRESSED_FILE}, the "
            "log of a finished run, so its final checkpoint is lost; restore it, or start a new run"
        )
    every = manifest["config"].get("checkpoint_every", 10)
    chunks = sum(line.endswith(b"\n") for line in read_lines(run_dir / METRICS_FILE))
    if not isinstance(every, int) or chunks > every:
        raise checkpoint.CheckpointError(
            f"{run_dir}: no checkpoint to resume from, yet its {METRICS_FILE} logs {chunks} "
            f"chunks (one is saved every {every}), so a checkpoint was written and is lost; "
            "restore it, or start a new run"
        )


def read_lines(path: Path, read: Callable[[Path], bytes] = Path.read_bytes) -> list[bytes]:
    """The complete lines of ``path`` (ending in a newline), as bytes, as ``read`` gives its
    content (:func:`uavpath.experiments.episodes.read_log_file` decompresses a log); none if it
    is missing."""
    try:
        data = read(path)
    except FileNotFoundError:
        return []
    except episodes.DamagedLog as e:
        raise rundir.RunDirError(str(e)) from None
    except OSError as e:
        raise rundir.RunDirError(f"cannot read {path}: {e.strerror or e}") from None
    return data.splitlines(keepends=True)


def _episode_row_ok(line: bytes, number: int) -> bool:
    try:
        (fields,) = list(csv.reader([line.decode("utf-8")]))
        episode, step, ret, length, outcome = fields
        return (int(episode) == number and int(step) >= 0 and math.isfinite(float(ret))
                and int(length) >= 0 and outcome in OUTCOMES)
    except ValueError:  # also UnicodeDecodeError, a wrong field count, csv.Error is not one
        return False
    except csv.Error:
        return False


def check_logs(run_dir: Path, episodes_logged: int, metrics_logged: int) -> None:
    """Refuse a resume, before anything is written, whose logs lack the rows the checkpoint
    counts or whose counted rows are not rows of these logs. The episode log is read in
    either form, plain or compressed (:func:`uavpath.experiments.episodes.log_file`)."""
    path = episodes.log_file(run_dir)
    lines = read_lines(path, episodes.read_log_file)
    header = ",".join(EPISODE_FIELDS)
    if lines and lines[0].rstrip(b"\r\n") != header.encode():
        raise rundir.RunDirError(
            f"{path}:1: not the header of an episode log ({header}); the file is damaged"
        )
    rows = [line for line in lines[1:] if line.endswith(b"\n")]
    if len(rows) < episodes_logged:
        raise rundir.RunDirError(
            f"{path} holds {len(rows)} episodes but the checkpoint counts {episodes_logged}: the log "
            "was cut or replaced, so the run cannot resume exactly"
        )
    for i, line in enumerate(rows[:episodes_logged]):
        if not _episode_row_ok(line, i):
            raise rundir.RunDirError(
                f"{path}:{i + 2}: not the row of episode {i} ({short_repr(line)}); the file is damaged"
            )
    path = run_dir / METRICS_FILE
    records = [line for line in read_lines(path) if line.endswith(b"\n")]
    if len(records) < metrics_logged:
        raise rundir.RunDirError(
            f"{path} holds {len(records)} records but the checkpoint counts {metrics_logged}: the log "
            "was cut or replaced, so the run cannot resume exactly"
        )
    for i, line in enumerate(records[:metrics_logged]):
        try:
            record = json.loads(line)
            ok = isinstance(record, dict) and isinstance(record.get("env_step"), int)
        except (ValueError, RecursionError):
            ok = False
        if not ok:
            raise rundir.RunDirError(
                f"{path}:{i + 1}: not a metrics record ({short_repr(line)}); the file is damaged"
            )
