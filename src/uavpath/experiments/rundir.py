"""Run folders: creation, the ``run.json`` manifest and resume checks.

A run folder holds everything one training run writes: ``run.json`` (resolved config,
seed, command line, start time, host, versions and git commit), the checkpoint
(:mod:`uavpath.experiments.checkpoint`) and logs, all written crash-safe with
:mod:`uavpath.files`. One process writes to a run folder at a time.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import platform
import re
import socket
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from uavpath.files import atomic_write_text

MANIFEST = "run.json"
_VERSIONED = ("uavpath", "jax", "jaxlib", "numpy", "optax", "gymnasium")


class RunDirError(RuntimeError):
    """A run folder cannot be created, read or resumed; the message names the folder."""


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
        if not (run_dir / MANIFEST).is_file():
            raise RunDirError(
                f"cannot resume {run_dir}: it has no {MANIFEST}, so it is not a run folder (check the path)"
            )
        return run_dir
    if out_dir is not None:
        run_dir = Path(out_dir)
        if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
            raise RunDirError(
                f"{run_dir} already exists and is not empty; choose another output folder, "
                f"or pass --resume {run_dir} to continue the run in it"
            )
        run_dir.mkdir(parents=True, exist_ok=True)
        return run_dir
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path("runs") / f"{_slug(name_hint)}-{stamp}"
    base.parent.mkdir(parents=True, exist_ok=True)
    for n in range(1, 1000):
        run_dir = base if n == 1 else base.with_name(f"{base.name}-{n}")
        try:
            run_dir.mkdir()  # exist_ok=False: two runs started in the same second differ
            return run_dir
        except FileExistsError:
            continue
    raise RunDirError(f"could not find a free folder name next to {base}")


# --------------------------------------------------------------------------- manifest


def versions() -> dict[str, str | None]:
    """Installed versions of uavpath and its main dependencies (``None`` if missing)."""
    found: dict[str, str | None] = {}
    for name in _VERSIONED:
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


def write_manifest(run_dir: str | Path, config: dict[str, Any], seed: int, command: Iterable[str]) -> Path:
    """Write ``run.json`` atomically and return its path.

    It records the resolved ``config``, ``seed``, the ``command`` line, the UTC start time,
    host name, platform, Python version, the :func:`versions` of the main packages, the
    JAX backend and devices, and the :func:`git_state` of the source tree.
    """
    import jax  # here, not at import time: reading manifests needs no JAX

    manifest = {
        "config": _canonical(config),
        "seed": int(seed),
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


def read_manifest(run_dir: str | Path) -> dict[str, Any]:
    """The parsed ``run.json`` of ``run_dir``; :class:`RunDirError` if missing or invalid."""
    path = Path(run_dir) / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        raise RunDirError(f"{path} does not exist: {run_dir} is not a run folder") from e
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RunDirError(f"{path} is not a readable JSON manifest: {e}") from e
    if not isinstance(manifest, dict) or not isinstance(manifest.get("config"), dict):
        raise RunDirError(f"{path} has no 'config' table; it was not written by uavpath")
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


def _lookup(config: Any, dotted: str) -> str:
    value = config
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            return "<absent>"
        value = value[part]
    return json.dumps(value)


def check_resume(
    run_dir: str | Path, config: dict[str, Any], may_change: Iterable[str] = ()
) -> dict[str, Any]:
    """Check that resuming ``run_dir`` with ``config`` continues the same run.

    Args:
      run_dir: the run folder to resume.
      config: the resolved config of the resumed invocation.
      may_change: dotted keys (``"total_steps"``, ``"agent.eval_every"``) allowed to differ,
        and everything below them.

    Returns:
      The stored manifest.

    Raises:
      RunDirError: naming every other key whose value differs, with both values.
    """
    manifest = read_manifest(run_dir)
    allowed = tuple(may_change)
    diffs = [
        d
        for d in _differences(manifest["config"], _canonical(config))
        if not any(d == a or d.startswith(a + ".") for a in allowed)
    ]
    if diffs:
        lines = "\n".join(
            f"  {d}: stored {_lookup(manifest['config'], d)}, requested {_lookup(_canonical(config), d)}"
            for d in diffs
        )
        raise RunDirError(
            f"cannot resume {run_dir}: the requested config differs from the one in its "
            f"{MANIFEST} in {len(diffs)} key(s):\n{lines}\n"
            "Resume with the original settings, or start a new run."
        )
    return manifest
