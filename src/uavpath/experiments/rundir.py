"""Run folders: creation, the ``run.json`` manifest and resume checks.

A run folder holds everything one training run writes: ``run.json`` (resolved config,
seed, command line, start time, host, versions and git commit), the checkpoint
(:mod:`uavpath.experiments.checkpoint`) and logs, all written crash-safe with
:mod:`uavpath.files`.

One process writes to a run folder (or a benchmark's results folder) at a time: :func:`lock`
holds an exclusive ``fcntl.flock`` on its ``.lock`` file, which names the holder's PID; the
operating system releases it when the process exits, also after a crash or ``SIGKILL``, so a
stale lock never blocks a resume.
"""

from __future__ import annotations

import contextlib
import datetime
import importlib.metadata
import json
import os
import platform
import re
import socket
import subprocess
import sys
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from uavpath.files import DamagedFile, NotARegularFile, atomic_write_text, kind, open_in_place, read_json
from uavpath.validate import UserError, short_repr

try:
    import fcntl
except ImportError:  # pragma: no cover - not on POSIX: no locking
    fcntl = None  # type: ignore[assignment]  # why: no fcntl off POSIX; its one use checks for None

# The layout of a run folder, run.json's "schema" (none: 1). 2: the settings pruned in 0.2 are
# gone and the model-selected weights are selected.npz (best.npz before); older folders load
# through uavpath.experiments.resume_checks.migrate.
SCHEMA = 2


class RunFile:
    """Every name uavpath writes in a run folder (``train``, ``plot``). The modules that write
    them take their names from here, so :data:`RUN_FILES`, the names no output option may
    name (:func:`check_not_owned`), is derived from what a run writes and cannot miss one
    (``tests/test_files_links.py`` also checks a finished run of each learner against it)."""

    MANIFEST = "run.json"
    LOCK = ".lock"
    CHECKPOINT = "checkpoint.npz"
    EPISODES = "episodes.csv"
    EPISODES_COMPRESSED = "episodes.csv.gz"  # the episode log of a finished run
    METRICS = "metrics.jsonl"
    VALIDATION = "validation.jsonl"
    SELECTED = "selected.npz"
    SELECTED_SCHEMA1 = "best.npz"  # selected.npz's name in run folders of schema 1
    TEACHER = "teacher.json"  # a DAgger student's record of its teacher's weights
    PLOT = "training.png"
    TENSORBOARD = "tb"
    SNAPSHOTS = "snapshots"


class ResultsFile:
    """Every name uavpath writes in a results folder (``benchmark``, ``report``), as
    :class:`RunFile` is for a run folder."""

    RECORD = "benchmark.json"
    LOCK = ".lock"
    TRIALS = "trials"
    BASELINES = "baselines"
    REPORT_MD = "report.md"
    REPORT_HTML = "report.html"
    FIGURES = "figures"
    JAX_CACHE = ".jax-cache"


MANIFEST = RunFile.MANIFEST
LOCK_FILE = RunFile.LOCK
def _names(layout: type) -> frozenset[str]:
    """The names a layout class declares (its upper-case attributes; plain ``str``, so that
    ``pathlib``'s globbing and every other string use take them as they are)."""
    return frozenset(v for k, v in vars(layout).items() if k.isupper())


RUN_FILES = _names(RunFile)
# What read_manifest needs of run.json (uavpath.files.check_shape); the schema's range is its own check.
MANIFEST_SHAPE = {"config": dict, "seed": int, "schema?": int, "preset?": (str, type(None)), "command?": list,
                  "resumes?": list}
RESULTS_FILES = _names(ResultsFile)
_VERSIONED = ("uavpath", "jax", "jaxlib", "numpy", "optax", "gymnasium")


class RunDirError(UserError, RuntimeError):
    """A run folder cannot be created, read or resumed; the message names the folder."""


class FolderInUse(RunDirError):
    """Another process holds the folder's lock; the message names its PID."""


def utc_now() -> str:
    """The current UTC time as ISO 8601 with seconds, e.g. ``2026-12-13T12:53:30Z``."""
    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


# --------------------------------------------------------------------------- run folders


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-.") or "run"


def create(out_dir: str | Path | None, name_hint: str, *, resume: bool = False) -> Path:
    """Make (or, with ``resume``, reopen) a run folder and return its path.

    Args:
      out_dir: the folder to use; ``None`` picks ``runs/<name_hint>-<UTC timestamp>``
        (with ``-2``, ``-3``… appended if that exists).
      name_hint: prefix of the default folder name, e.g. ``"itd3-E5"``.
      resume: ``out_dir`` must be an existing run folder (with ``run.json``) to continue.

    Raises:
      RunDirError: ``out_dir`` exists and is not empty (and ``resume`` is false), or
        ``resume`` is true and ``out_dir`` is not a run folder.
    """
    if resume:
        if out_dir is None:
            raise RunDirError("resume needs the folder of the run to continue")
        run_dir = Path(out_dir)
        if not run_dir.exists():
            raise RunDirError(f"cannot resume {run_dir}: no such folder (check the path)")
        if not (run_dir / MANIFEST).is_file():
            raise RunDirError(
                f"cannot resume {run_dir}: it has no {MANIFEST}, so it is not a run folder (check the path)"
            )
        check_no_links(run_dir)
        return run_dir
    if out_dir is not None:
        run_dir = check_new(out_dir)
        _mkdir(run_dir, parents=True, exist_ok=True)
        return run_dir
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path("runs") / f"{_slug(name_hint)}-{stamp}"
    _mkdir(base.parent, parents=True, exist_ok=True)
    for n in range(1, 1000):
        run_dir = base if n == 1 else base.with_name(f"{base.name}-{n}")
        try:
            run_dir.mkdir()  # exist_ok=False: two runs started in the same second differ
            return run_dir
        except FileExistsError:
            continue
        except OSError as e:
            raise RunDirError(f"cannot create the run folder {run_dir}: {e.strerror or e}") from None
    raise RunDirError(f"could not find a free folder name next to {base}")


def check_new(out_dir: str | Path) -> Path:
    """``out_dir`` as a Path if :func:`create` can start a new run there (it is missing or an
    empty folder); else the :class:`RunDirError` that :func:`create` would raise. Nothing is
    made, so a caller can check before any long set-up."""
    run_dir = Path(out_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(f"{run_dir} is a file, not a folder; choose another output folder")
    if (run_dir / MANIFEST).is_file():
        raise RunDirError(
            f"{run_dir} already holds a run; continue it with --resume {run_dir} (a run "
            "stopped before its first checkpoint starts again from scratch), or choose "
            "another output folder"
        )
    try:
        stray = run_dir.exists() and any(p.name != LOCK_FILE for p in run_dir.iterdir())
    except OSError as e:
        raise RunDirError(f"cannot read the folder {run_dir}: {e.strerror or e}") from None
    if stray:
        raise RunDirError(
            f"{run_dir} already exists and is not empty, and it is not a run folder (no "
            f"{MANIFEST}), so --resume {run_dir} cannot continue it either; choose another "
            "output folder"
        )
    return run_dir


def check_no_links(folder: str | Path, what: str = "run folder") -> None:
    """Raise :class:`RunDirError` if an entry of ``folder`` (a run or results folder) is a
    symbolic link: uavpath writes its files in place, and a link (``episodes.csv``, ``.lock``,
    ``tb``...) would lead those writes out of the folder. Checked before anything is written."""
    try:
        links = sorted(p.name for p in Path(folder).iterdir() if p.is_symlink())
    except OSError as e:
        raise RunDirError(f"cannot read the {what} {folder}: {e.strerror or e}") from None
    if links:
        raise RunDirError(
            f"the {what} {folder} holds symbolic links ({', '.join(links)}): uavpath writes the "
            "files of its folders in place and never through a link; replace them with the files "
            "(or copy the folder with cp -L) and try again"
        )


def check_not_owned(path: str | Path, option: str, may_replace: Iterable[str] = ()) -> None:
    """Raise :class:`RunDirError` if the output file ``path`` (of option ``option``) names a
    file that uavpath writes inside a run folder (:data:`RUN_FILES`, the folder holding
    ``run.json``) or a results folder (:data:`RESULTS_FILES`, holding ``benchmark.json``), in
    it or below it: ``export RUN --onnx RUN/checkpoint.npz`` must not replace the checkpoint.
    ``may_replace``: paths relative to such a folder the caller writes itself
    (``plot``: ``training.png``). A new file of another name in such a folder is allowed."""
    p = Path(os.path.abspath(path))
    allowed = set(may_replace)
    for folder in p.parents:
        rel = p.relative_to(folder)
        for marker, names, what in ((MANIFEST, RUN_FILES, "run folder"),
                                    (ResultsFile.RECORD, RESULTS_FILES, "results folder")):
            if rel.parts[0] in names and rel.as_posix() not in allowed and (folder / marker).is_file():
                raise RunDirError(
                    f"option {option}: {path} is {rel.as_posix()} of the {what} {folder}, which "
                    "uavpath writes itself; write to a file of another name"
                )


def _mkdir(path: Path, **kwargs: Any) -> None:
    """``path.mkdir(**kwargs)``; an OS refusal becomes a :class:`RunDirError` naming it."""
    try:
        path.mkdir(**kwargs)
    except OSError as e:
        raise RunDirError(f"cannot create the folder {path}: {e.strerror or e}") from None


# --------------------------------------------------------------------------- locks

_held: dict[Path, list[int]] = {}  # folder -> [lock file descriptor, nesting depth]


@contextlib.contextmanager
def lock(folder: str | Path, what: str = "run folder") -> Iterator[None]:
    """Hold the exclusive write lock of ``folder`` for the block (re-entrant in one process).

    Takes ``fcntl.flock`` on ``folder/.lock`` and writes this process's PID into it; the lock
    goes with the process, so a crashed or killed writer never leaves a folder locked. A
    ``.lock`` that is a symbolic link or not a regular file is refused, never followed.

    Raises:
      FolderInUse: another process holds it (the message names its PID).
      RunDirError: the lock file cannot be created (the folder is missing or read-only).
    """
    key = Path(folder).resolve()
    if key in _held or fcntl is None:
        if key in _held:
            _held[key][1] += 1
        try:
            yield
        finally:
            if key in _held:
                _held[key][1] -= 1
        return
    path = key / LOCK_FILE
    try:
        fd = open_in_place(path, os.O_RDWR | os.O_CREAT)  # a link would carry the PID elsewhere
    except NotARegularFile as e:
        raise RunDirError(f"cannot lock the {what} {folder}: {e}") from None
    except OSError as e:
        raise RunDirError(f"cannot lock the {what} {folder}: {path}: {e.strerror or e}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise FolderInUse(
            f"the {what} {folder} is in use by another uavpath process (PID {holder}); wait "
            "for it to finish or stop it, then try again"
        ) from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _held[key] = [fd, 1]
        yield
    finally:
        _held.pop(key, None)
        os.close(fd)  # releases the lock


# --------------------------------------------------------------------------- manifest


def versions(names: Iterable[str] = _VERSIONED) -> dict[str, str | None]:
    """Installed versions of ``names`` (default: uavpath and its main dependencies; ``None``
    if missing)."""
    found: dict[str, str | None] = {}
    for name in names:
        try:
            found[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            found[name] = None
    return found


def _git(*args: str) -> str | None:
    # The repository holding this source file: the code that runs, whatever the cwd.
    try:
        out = subprocess.run(
            ["git", *args],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_state() -> dict[str, Any]:
    """``{"commit": sha or None, "dirty": bool or None}`` of the uavpath source tree."""
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def _canonical(config: dict[str, Any]) -> dict[str, Any]:
    """``config`` as JSON would give it back (tuples become lists), or a clear TypeError."""
    try:
        return json.loads(json.dumps(config))
    except (TypeError, ValueError) as e:
        raise TypeError(
            f"the run config must be JSON-serialisable (dicts, lists, str, numbers, bool, "
            f"None); convert dataclasses with dataclasses.asdict first: {e}"
        ) from e


def write_manifest(run_dir: str | Path, config: dict[str, Any], seed: int, command: Iterable[str],
                   preset: str | None = None) -> Path:
    """Write ``run.json`` atomically and return its path.

    It records the resolved ``config``, ``seed``, the named ``preset`` it was made from (``uavpath
    train --preset NAME``; ``null`` for none), the ``command`` line, the UTC start time,
    host name, platform, Python version, the :func:`versions` of the main packages, the
    JAX backend and devices, and the :func:`git_state` of the source tree.
    """
    import jax  # here, not at import time: reading manifests needs no JAX

    manifest = {
        "schema": SCHEMA,
        "config": _canonical(config),
        "seed": int(seed),
        "preset": preset,
        "command": [str(a) for a in command],
        "started": utc_now(),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "versions": versions(),
        "jax_backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "git": git_state(),
    }
    path = Path(run_dir) / MANIFEST
    atomic_write_text(path, json.dumps(manifest, indent=2) + "\n")
    return path


def record_resume(
    run_dir: str | Path, config: dict[str, Any], env_step: int, command: Iterable[str],
    migrate: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Rewrite ``run.json`` (atomically) for a resume of ``run_dir`` from ``env_step``; returns it.

    Its ``config`` becomes the resumed invocation's resolved ``config`` (which
    :func:`check_resume` has compared with the stored one), so that what evaluates, exports or
    ships the run reads the budget it was trained to, not the first start's. A list
    ``resumes`` gains one entry: ``env_step``, the UTC ``time``, the ``command`` line, the
    dotted keys whose value ``changed`` (``{key: [before, after]}``, ``null`` for absent),
    and the :func:`git_state` and :func:`versions` the resume ran with. What the start
    recorded (``started``, ``git``, ``versions``, ``command``) stays as it was, but for the
    ``schema``, which becomes this version's: ``migrate`` (as in :func:`check_resume`) turns the
    stored config of an older schema into this version's before the keys are compared.
    """
    manifest = read_manifest(run_dir)
    before, after = manifest["config"], _canonical(config)
    before = migrate(before) if migrate else before

    def value(tree: Any, dotted: str) -> Any:
        found = _value(tree, dotted)
        return None if found is _ABSENT else found

    changed = {d: [value(before, d), value(after, d)] for d in _differences(before, after)}
    entry = {"env_step": int(env_step), "time": utc_now(), "command": [str(a) for a in command],
             "changed": changed, "git": git_state(), "versions": versions()}
    manifest = {**manifest, "schema": SCHEMA, "config": after,
                "resumes": [*manifest.get("resumes", []), entry]}
    atomic_write_text(Path(run_dir) / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return manifest


def read_manifest(run_dir: str | Path) -> dict[str, Any]:
    """The parsed ``run.json`` of ``run_dir``; :class:`RunDirError` if missing or invalid."""
    path = Path(run_dir) / MANIFEST
    if not Path(run_dir).is_dir():
        what = kind(run_dir)
        why = "no such folder" if what == "missing" else f"it is {what}"
        raise RunDirError(f"{run_dir} is not a run folder: {why}")
    try:
        manifest = read_json(path, MANIFEST_SHAPE)
    except FileNotFoundError:
        raise RunDirError(f"{path} does not exist: {run_dir} is not a run folder") from None
    except OSError as e:
        raise RunDirError(f"{path} is not a readable JSON manifest: {e.strerror or e}") from None
    except DamagedFile as e:  # names the file and the key
        raise RunDirError(str(e)) from None
    schema = manifest.get("schema", 1)
    if isinstance(schema, bool) or not isinstance(schema, int) or not 1 <= schema <= SCHEMA:
        raise RunDirError(f"{path} has schema {short_repr(schema)}; this uavpath reads schemas 1 to {SCHEMA} "
                          "(a newer uavpath wrote it?)")
    return manifest


def _differences(stored: Any, requested: Any, prefix: str = "") -> list[str]:
    """Dotted key paths where two JSON values differ (recursing into dicts)."""
    if isinstance(stored, dict) and isinstance(requested, dict):
        diffs = []
        for key in sorted(set(stored) | set(requested), key=str):
            where = f"{prefix}.{key}" if prefix else str(key)
            if key not in stored or key not in requested:
                diffs.append(where)
            else:
                diffs.extend(_differences(stored[key], requested[key], where))
        return diffs
    return [] if stored == requested else [prefix or "<config>"]


_ABSENT = object()


def _value(config: Any, dotted: str) -> Any:
    """The value at dotted key ``dotted`` of ``config``, or ``_ABSENT``."""
    value = config
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            return _ABSENT
        value = value[part]
    return value


def lookup(config: Any, dotted: str) -> str:
    """The JSON text of the value at dotted key ``dotted`` of ``config``, or ``<absent>``."""
    value = _value(config, dotted)
    if value is _ABSENT:
        return "<absent>"
    text = json.dumps(value)
    return text if len(text) <= 80 else text[:77] + "..."


def differences(stored: Any, requested: Any, may_change: Iterable[str] = ()) -> list[str]:
    """Dotted keys where ``requested`` (canonicalised as JSON) differs from the ``stored`` JSON
    config, leaving out ``may_change`` keys and everything below them."""
    allowed = tuple(may_change)
    requested = _canonical(requested)
    return [
        d
        for d in _differences(stored, requested)
        if not any(d == a or d.startswith(a + ".") for a in allowed)
    ]


def check_resume(
    run_dir: str | Path, config: dict[str, Any], may_change: Iterable[str] = (),
    migrate: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Check that resuming ``run_dir`` with ``config`` continues the same run.

    Args:
      run_dir: the run folder to resume.
      config: the resolved config of the resumed invocation.
      may_change: dotted keys (``"total_steps"``, ``"agent.eval_every"``) allowed to differ,
        and everything below them.
      migrate: turns the stored config of an older schema into this version's
        (:func:`uavpath.experiments.resume_checks.migrate`) before comparing.

    Returns:
      The stored manifest.

    Raises:
      RunDirError: naming every other key whose value differs, with both values (one line).
    """
    manifest = read_manifest(run_dir)
    stored = migrate(manifest["config"]) if migrate else manifest["config"]
    diffs = differences(stored, config, may_change)
    if diffs:
        requested = _canonical(config)
        keys = "; ".join(
            f"{d}: stored {lookup(stored, d)}, requested {lookup(requested, d)}" for d in diffs
        )
        raise RunDirError(
            f"cannot resume {run_dir}: the requested config differs from the one in its "
            f"{MANIFEST} in {len(diffs)} key(s): {keys}. Resume with the original settings, "
            "or start a new run."
        )
    return manifest
